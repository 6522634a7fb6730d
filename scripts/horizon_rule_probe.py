"""Val-only: the input rule's centre clause (FORMAT.md, "Unusable boxes") on low cameras.

A camera just above half a person's height (0.85 m for the assumed 1.7 m) sees the box centres
of people taller than twice its height above the horizon, and the rule drops those boxes (the
half-height point's back-projection needs the centre below the horizon). An estimator that
reprojects the feet (``SmootherConfig.reproject = "foot"``) does not need it. This runs the
val parts of the three training scenes, noisy, rollout, each sequence rendered with one of K
random cameras whose height is redrawn uniform in ``--heights`` (image size and FOV as
:func:`hybrid_vb.data.render.random_cameras`), through the estimator's path with the whole
rule (``centre``, today) and without the centre clause (``foot``), network alone and online
hybrid, every estimate scored against the full set of boxes on the positions both rules
estimate. The val harnesses (``val_batch.py``) apply no rule at all: that is the third row.

    python scripts/horizon_rule_probe.py --cameras 16 --seed 7 --jobs 2
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hybrid_vb import parallel  # noqa: E402
from hybrid_vb.data.eth_ucy import TRAIN_SCENES  # noqa: E402
from hybrid_vb.data.render import RenderConfig, random_cameras, render_scene  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.inputs import drop_unusable_boxes  # noqa: E402
from hybrid_vb.metrics import error_terms, ratio_interval, summarize  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.model.rollout import rollout_sequences  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402

RULES = {"centre": dict(centre=True), "foot": dict(centre=False), "none": None}


def low_cameras(k: int, seed: int, lo: float, hi: float):
    rng = np.random.default_rng([seed, 85])
    return [replace(c, camera_height=float(rng.uniform(lo, hi)))
            for c in random_cameras(k, seed)]


def _setup(model, smooth, cfgd, seqs):
    torch.set_num_threads(1)
    return {"model": model, "smooth": smooth, "cfg": SmootherConfig.from_dict(cfgd),
            "seqs": seqs}


def _task(state, task):
    rule, i = task
    run = run_rollout(state["model"], state["seqs"][rule][i], state["cfg"], state["smooth"])
    return run.camera, run.positions, run.positions_cov


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--heights", type=float, nargs=2, default=(0.85, 0.95))
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    a = p.parse_args()
    torch.set_num_threads(1)
    model, tcfg, calib, _ = load_checkpoint(a.checkpoint)
    cfg = SmootherConfig.from_dict(calib["smoother"])
    cams = low_cameras(a.cameras, a.seed, *a.heights)
    seqs, cam_of = [], []
    for scene in TRAIN_SCENES:
        for c, cam in enumerate(cams):
            rc = RenderConfig(camera=cam, condition="noisy")
            for j, s in enumerate(render_scene(scene, "intra", "val", rc, seed=a.seed)):
                if j % a.cameras == c:
                    seqs.append(s)
                    cam_of.append(c)
    cam_of = np.array(cam_of)
    by_rule, dropped = {}, {}
    for name, kw in RULES.items():
        if kw is None:
            by_rule[name], dropped[name] = seqs, 0
            continue
        out = [drop_unusable_boxes(s, **kw) for s in seqs]
        by_rule[name] = [o[0] for o in out]
        dropped[name] = sum(o[1].count for o in out)
    n_obs = int(sum(s.observed.sum() for s in seqs))
    print(f"{len(seqs)} val sequences, {a.cameras} cameras {a.heights[0]:g}-{a.heights[1]:g} m "
          f"(seed {a.seed}); {n_obs} boxes; dropped: "
          + ", ".join(f"{k} {v}" for k, v in dropped.items()))
    est = {}
    for name in RULES:
        net = rollout_sequences(model, by_rule[name], tcfg.smooth_states)
        est[f"network, {name}"] = [(r["camera"], r["positions"], r["positions_cov"])
                                   for r in net]
    tasks = [(name, i) for name in RULES for i in range(len(seqs))]
    got = {name: [None] * len(seqs) for name in RULES}
    for j, out in parallel.run(_task, tasks, a.jobs, setup=_setup,
                               setup_args=(model, tcfg.smooth_states, cfg.to_dict(), by_rule)):
        if isinstance(out, parallel.TaskFailure):
            raise SystemExit(f"task {tasks[j]}: {out.message}")
        got[tasks[j][0]][tasks[j][1]] = out
    for name in RULES:
        est[f"online, {name}"] = got[name]
    # score every estimate on the positions all of them estimate
    terms = {k: [] for k in est}
    for i, s in enumerate(seqs):
        ok = np.ones(s.observed.shape, bool)
        for v in est.values():
            ok &= np.isfinite(v[i][1][..., 0])
        for k, v in est.items():
            cam, pos, cov = v[i]
            pos = np.where(ok[..., None], pos, np.nan)
            terms[k].append(error_terms(s, cam, pos, "rollout", cov))
    print("| estimate | dx | dt | in95 | " + " | ".join(f"cam {c} ({cams[c].camera_height:.2f}"
                                                    " m)" for c in range(a.cameras)) + " |")
    for k, t in terms.items():
        m = summarize(t)
        per = [summarize([t[i] for i in np.flatnonzero(cam_of == c)]) for c in range(a.cameras)]
        print(f"| {k} | {m['dx']:.3f} | {m['dt']:.3f} | {m.get('in95', float('nan')):.3f} | "
              + " | ".join(f"{q['dx']:.2f}/{q['dt']:.2f}" for q in per) + " |")
    print("\nfoot / centre and none / centre, paired (95 % bootstrap over sequences):")
    for kind in ("network", "online"):
        for other in ("foot", "none"):
            cells = [f"{key} {r:.3f} [{lo:.3f}, {hi:.3f}]" for key in ("dx", "dt")
                     for r, lo, hi in [ratio_interval(terms[f"{kind}, {other}"],
                                                      terms[f"{kind}, centre"], key)]]
            print(f"| {kind}, {other} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
