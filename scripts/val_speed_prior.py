"""Val-only: the absolute-motion speed prior (factors/speed_prior.py) against today's refine-on
and refine-off, on the val parts of the three training scenes rendered with K random cameras
(scripts/absmotion_probe.py's draw). Prints dx / dt pooled and per camera.

    python scripts/val_speed_prior.py --cameras 8 --jobs 2
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import print_per_camera, run_pool, val_sequences  # noqa: E402

from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.metrics import error_terms  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.model.rollout import rollout_sequences  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402

G: dict = {}


def _one(args):
    torch.set_num_threads(1)
    name, cfgd, i = args
    seq = G["seqs"][i]
    run = run_rollout(G["model"], seq, SmootherConfig.from_dict(cfgd), G["smooth"])
    return name, i, error_terms(seq, run.camera, run.positions, "rollout", run.positions_cov)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--cameras", type=int, default=8)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--part", default="val")
    p.add_argument("--scenes", nargs="+", default=None)
    p.add_argument("--variants", nargs="+", default=None)
    p.add_argument("--grid", action="store_true", help="add a grid of speed-prior settings")
    a = p.parse_args()
    torch.set_num_threads(1)
    model, tcfg, calib, _ = load_checkpoint("hybrid_vb/checkpoints/vb_i_all_noisy.pt")
    kw = {} if a.scenes is None else {"scenes": a.scenes}
    seqs, cam_of, cams = val_sequences(a.cameras, a.seed, a.part, **kw)
    base = SmootherConfig.from_dict(calib["smoother"])
    variants = {
        "today": base,
        "speed both": replace(base, speed_prior=(0.14, 0.03, 0.44, 0.19), speed_on="both"),
        "speed tracks": replace(base, speed_prior=(0.14, 0.03, 0.44, 0.19), speed_on="tracks"),
        "speed camera": replace(base, speed_prior=(0.14, 0.03, 0.44, 0.19), speed_on="camera"),
    }
    if a.grid:
        for on in ("tracks", "both"):
            for sw in (0.12, 0.19, 0.26):
                for ss, ws in ((0.03, 0.14), (0.06, 0.3)):
                    variants[f"{on} walk {sw} stand {ss} w {ws}"] = replace(
                        base, speed_prior=(ws, ss, 0.44, sw), speed_on=on)
    if a.variants:
        variants = {k: v for k, v in variants.items() if k in a.variants}
    G.update(model=model, seqs=seqs, smooth=tcfg.smooth_states)
    raw = rollout_sequences(model, seqs, tcfg.smooth_states)
    res = {"refine-off": [error_terms(s, r["camera"], r["positions"], "rollout")
                          for s, r in zip(seqs, raw)]}
    tasks = [(k, v.to_dict(), i) for k, v in variants.items() for i in range(len(seqs))]
    res.update(run_pool(_one, tasks, variants, len(seqs), a.jobs))
    print(f"{len(seqs)} sequences; dx / dt pooled, then per camera")
    print_per_camera(res, cam_of, len(cams))


if __name__ == "__main__":
    main()
