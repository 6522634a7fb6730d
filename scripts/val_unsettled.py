"""Val-only: how far the batch's plain Gauss-Newton is from settled at its iteration cap.

For every val sequence (the three training scenes' val parts, K random cameras as
``scripts/val_batch.py``), the batch run with the shipped calibration (``batch_solve="gn"``):
its iterations and its last step's largest entry (m or rad). For the sequences flagged
``batch_unsettled`` (:data:`hybrid_vb.batch.UNSETTLED_STEP`), the same sequence with
``batch_solve`` "best" and "guarded" beside: dx / dt / dx_rel of each.

    python scripts/val_unsettled.py --cameras 16 --seed 7 --jobs 2
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import val_sequences  # noqa: E402

from hybrid_vb import batch  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.metrics import error_terms, summarize  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402

STATE: dict = {}
SOLVES: list = []  # (iterations, last step) of each batch solve in this process


def _recording_solve(self):
    try:
        return _solve(self)
    finally:
        SOLVES.append((self.sm.iterations, self.sm.last_step))


_solve = batch.BatchGraph.solve
batch.BatchGraph.solve = _recording_solve


def _task(i: int):
    torch.set_num_threads(1)
    model, smooth, cfg = STATE["model"], STATE["smooth"], STATE["cfg"]
    seq = STATE["seqs"][i]
    rows = []
    for mode in ("gn", "best", "guarded"):
        run = run_rollout(model, seq, replace(cfg, batch_solve=mode), smooth, batch=True)
        s = summarize([error_terms(seq, run.smoothed_camera, run.smoothed_positions, "rollout",
                                   run.smoothed_positions_cov, run.smoothed_camera_cov)])
        rows.append((mode, s["dx"], s["dt"], s.get("dx_rel", float("nan"))))
        if mode == "gn":
            its, last = SOLVES[-1] if SOLVES else (0, float("nan"))
            flagged = run.batch_unsettled is not None
            if not flagged:
                break
    return i, seq.T, its, last, flagged, rows


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    a = p.parse_args()
    torch.set_num_threads(1)
    model, tcfg, calib, _ = load_checkpoint(a.checkpoint)
    seqs, _, _ = val_sequences(a.cameras, a.seed, "val")
    STATE.update(model=model, smooth=tcfg.smooth_states, seqs=seqs,
                 cfg=SmootherConfig.from_dict(calib["smoother"]))
    with multiprocessing.get_context("fork").Pool(a.jobs) as pool:
        out = sorted(pool.imap_unordered(_task, range(len(seqs))))
    its = np.array([r[2] for r in out])
    last = np.array([r[3] for r in out])
    cap = its >= batch.BATCH_ITERS
    print(f"{len(out)} val sequences (seed {a.seed}, {a.cameras} cameras): {int(cap.sum())} "
          f"batch solves at the cap of {batch.BATCH_ITERS}")
    q = np.quantile(last[cap], [0.5, 0.9, 1.0]) if cap.any() else [np.nan] * 3
    print(f"last step at the cap (m or rad): median {q[0]:.3g}, 90 % {q[1]:.3g}, "
          f"max {q[2]:.3g}")
    for thr in (0.01, 0.1, 0.3, batch.UNSETTLED_STEP):
        print(f"  at the cap with a last step above {thr:g}: {int((cap & (last > thr)).sum())}")
    print("flagged batch_unsettled: sequence (frames, last step): dx / dt / dx_rel per solve")
    for i, T, _, step, flagged, rows in out:
        if flagged:
            cells = "; ".join(f"{m} {dx:.3f} / {dt:.3f} / {r:.3f}" for m, dx, dt, r in rows)
            print(f"  {i} ({T}, {step:.3g}): {cells}")


if __name__ == "__main__":
    main()
