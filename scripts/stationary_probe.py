"""Val-only probe: can the shipped batch's own estimate with wheel odometry tell who stands?

scripts/odometry_bound.py finds that standing pedestrians held still (by an oracle that knows
who stands) would take the camera's error to about 0.74x dead reckoning's, and
scripts/val_odometry.py that a tight per-step standing mode (the max-mixture speed prior)
makes things worse. This probe measures a windowed test instead: per track and step, the speed
of a straight line fitted to the batch's estimated positions over the seen frames within
``+-w`` of the step; "standing" below a threshold. Scored against the truth (a true step shorter
than 1 cm) as precision and recall over the seen steps, and the share of flagged steps whose
true step is at least 5 cm (walkers that would be held still).

    python scripts/stationary_probe.py --cameras 8
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import val_sequences  # noqa: E402

from hybrid_vb.data.odometry import OdometryConfig, with_odometry  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.metrics import gt_in_first_camera  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402
from hybrid_vb.stationary import window_speed as line_speed  # noqa: E402

G: dict = {}
STAND_TRUE = 0.01  # m per step: the truth's standing step (odometry_bound.py's oracle)


def _one(i):
    torch.set_num_threads(1)
    seq = G["seqs"][i]
    run = run_rollout(G["model"], seq, G["cfg"], G["smooth"], batch=True)
    return i, run.smoothed_positions


def window_speed(pos: np.ndarray, seen: np.ndarray, w: int) -> np.ndarray:
    """(T - 1, N) speed (m per step) of a line fitted to the seen positions within ``+-w``
    frames of each step's two ends; NaN with fewer than three such frames."""
    T, N = seen.shape
    out = np.full((T - 1, N), np.nan)
    for n in range(N):
        for t in range(T - 1):
            f = np.arange(max(0, t - w), min(T, t + 2 + w))
            f = f[seen[f, n] & np.isfinite(pos[f, n, 0])]
            if len(f) < 3:
                continue
            out[t, n] = line_speed(f, pos[f, n])
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cameras", type=int, default=8)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--odometry-seed", type=int, default=11)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    a = p.parse_args()
    torch.set_num_threads(1)
    model, tcfg, calib, _ = load_checkpoint(a.checkpoint)
    seqs, _, _ = val_sequences(a.cameras, a.seed)
    seqs = [with_odometry(s, OdometryConfig(kind="wheel"), a.odometry_seed) for s in seqs]
    G.update(model=model, seqs=seqs, cfg=SmootherConfig.from_dict(calib["smoother"]),
             smooth=tcfg.smooth_states)
    est = [None] * len(seqs)
    with multiprocessing.get_context("fork").Pool(a.jobs) as pool:
        for i, pos in pool.imap_unordered(_one, range(len(seqs)), chunksize=4):
            est[i] = pos
    truth_step, seen_step = [], []
    for s in seqs:
        _, pg = gt_in_first_camera(s)
        seen = s.observed & np.isfinite(pg[..., 0])
        truth_step.append(np.linalg.norm(pg[1:] - pg[:-1], axis=-1))
        seen_step.append(seen[:-1] & seen[1:])
    ts = np.concatenate([x.ravel() for x in truth_step])
    ss = np.concatenate([x.ravel() for x in seen_step])
    stand = ss & (ts < STAND_TRUE)
    print(f"{len(seqs)} val sequences, {a.cameras} random cameras (seed {a.seed}), wheel seed "
          f"{a.odometry_seed}, the shipped batch; {ss.sum()} seen steps, {stand.sum()} standing "
          f"(true step < {STAND_TRUE} m)\n")
    print("| window +-w | threshold [m/step] | flagged | precision | recall | flagged walkers "
          "(true step >= 5 cm) |\n|---:|---:|---:|---:|---:|---:|")
    for w in (2, 4, 8):
        sp = np.concatenate([window_speed(e, s.observed & np.isfinite(e[..., 0]), w).ravel()
                             for e, s in zip(est, seqs)])
        for thr in (0.02, 0.04, 0.06):
            flag = ss & np.isfinite(sp) & (sp < thr)
            prec = (flag & stand).sum() / max(flag.sum(), 1)
            rec = (flag & stand).sum() / max(stand.sum(), 1)
            walk = (flag & (ts >= 0.05)).sum() / max(flag.sum(), 1)
            print(f"| {w} | {thr} | {flag.sum()} | {prec:.3f} | {rec:.3f} | {walk:.3f} |")


if __name__ == "__main__":
    main()
