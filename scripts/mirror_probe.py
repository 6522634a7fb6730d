"""Val-only: the network alone, plain against mirror-averaged (hybrid_vb/model/mirror.py), on
the val parts of the three training scenes rendered with K random cameras (absmotion_probe's
draw), noisy, rollout. Rows: the plain network; its rollout of the mirrored sequences,
mirrored back; the two rollouts averaged afterwards (poses, or steps re-integrated); the
per-step average inside the network (what ``ModelConfig.mirror_average`` does). Ratios to the
plain network with 95 % paired bootstrap intervals.

    python scripts/mirror_probe.py --cameras 16 --seed 7
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import integrate, val_sequences  # noqa: E402

from hybrid_vb import geometry as geo  # noqa: E402
from hybrid_vb.metrics import error_terms, ratio_interval, summarize  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.model.mirror import MirrorAveraged  # noqa: E402
from hybrid_vb.model.rollout import rollout_sequences  # noqa: E402


def mirrored(s):
    """The sequence seen in a mirror about the principal column (truth mirrored too)."""
    cx = s.intrinsics[0, 2]
    b = s.boxes.copy()
    b[..., 0], b[..., 2] = 2 * cx - s.boxes[..., 2], 2 * cx - s.boxes[..., 0]
    cam = s.gt_camera * [1, -1, -1]
    return replace(s, boxes=b, gt_camera=cam, gt_positions=s.gt_positions * [1, -1])


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    a = p.parse_args()
    torch.set_num_threads(1)
    model, tcfg, _, _ = load_checkpoint(a.checkpoint, plain=True)
    seqs, _, _ = val_sequences(a.cameras, a.seed)
    sm = tcfg.smooth_states
    raw = rollout_sequences(model, seqs, sm)
    raw_m = rollout_sequences(model, [mirrored(s) for s in seqs], sm)
    per_step = rollout_sequences(MirrorAveraged(model), seqs, sm)
    rows: dict[str, list] = {k: [] for k in (
        "plain network", "mirrored sequences, mirrored back", "two rollouts, poses averaged",
        "two rollouts, steps averaged", "per-step average (mirror_average)")}
    for s, r, m, q in zip(seqs, raw, raw_m, per_step):
        cm = m["camera"] * [1, -1, -1]
        pm = m["positions"] * [1, -1]
        ca = r["camera"].copy()
        ca[:, :2] = 0.5 * (r["camera"][:, :2] + cm[:, :2])
        ca[:, 2] = geo.wrap_angle(r["camera"][:, 2]
                                  + 0.5 * geo.wrap_angle(cm[:, 2] - r["camera"][:, 2]))
        both = np.isfinite(r["positions"]) & np.isfinite(pm)
        pa = np.where(both, 0.5 * (r["positions"] + pm),
                      np.where(np.isfinite(r["positions"]), r["positions"], pm))
        e1 = geo.pose_between(r["camera"][:-1], r["camera"][1:])
        e2 = geo.pose_between(cm[:-1], cm[1:])
        st = 0.5 * (e1 + e2)
        st[:, 2] = geo.wrap_angle(e1[:, 2] + 0.5 * geo.wrap_angle(e2[:, 2] - e1[:, 2]))
        cs = integrate(st)
        rel1 = geo.transform_to(r["camera"][:, None, :], r["positions"])
        rel2 = geo.transform_to(cm[:, None, :], pm)
        both = np.isfinite(rel1) & np.isfinite(rel2)
        rel = np.where(both, 0.5 * (rel1 + rel2), np.where(np.isfinite(rel1), rel1, rel2))
        for k, (cam, pos) in zip(rows, [(r["camera"], r["positions"]), (cm, pm), (ca, pa),
                                        (cs, geo.transform_from(cs[:, None, :], rel)),
                                        (q["camera"], q["positions"])]):
            rows[k].append(error_terms(s, cam, pos, "rollout"))
    print(f"{len(seqs)} val sequences, {a.cameras} random cameras (seed {a.seed}), {a.checkpoint}"
          " (its network), noisy, rollout\n\n| network alone | dx | dt | dx_rel | dr | dx / plain"
          " | dt / plain |\n|---|---:|---:|---:|---:|---|---|")
    for k, t in rows.items():
        m = summarize(t)
        cells = [f"x{r:.3f} [{lo:.3f}, {hi:.3f}]" for key in ("dx", "dt")
                 for r, lo, hi in [ratio_interval(t, rows["plain network"], key)]]
        print(f"| {k} | {m['dx']:.3f} | {m['dt']:.3f} | {m['dx_rel']:.3f} | {m['dr']:.4f} | "
              + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
