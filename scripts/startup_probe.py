"""Val-only probe (issue "Absolute motion"): how the camera's forward step error depends on the
frame index (the rollout starts at frame 0 with no motion known), for the network alone and
the online hybrid of the shipped model. Prints, per frame-index bin, the mean true forward
step, the network's and the refined one's (camera frame of t - 1, m per step), and their ratio.

    python scripts/startup_probe.py 16 7     # val, 16 random cameras (seed 7), noisy, rollout

Writes /tmp/startup_steps.npy (one row per step: sequence, t, true, network, refined,
people in view).
"""

import sys
from multiprocessing import get_context

import numpy as np
import torch

sys.path.insert(0, "scripts")
from absmotion_probe import val_sequences  # noqa: E402

from hybrid_vb import geometry as geo  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402

K = int(sys.argv[1]) if len(sys.argv) > 1 else 16
SEED = int(sys.argv[2]) if len(sys.argv) > 2 else 7
CKPT = sys.argv[3] if len(sys.argv) > 3 else "hybrid_vb/checkpoints/vb_r_all_noisy.pt"
seqs, cam_of, cams = val_sequences(K, SEED)
model, tcfg, cal, _ = load_checkpoint(CKPT)
scfg = SmootherConfig.from_dict(cal["smoother"])


def task(i):
    torch.set_num_threads(1)
    seq = seqs[i]
    preds = {}
    run = run_rollout(model, seq, scfg, tcfg.smooth_states,
                      on_prediction=lambda t, p: preds.__setitem__(t, p))
    gc = seq.gt_camera
    nvis = np.isfinite(seq.boxes[..., 0]).sum(1)
    return [(i, t, geo.pose_between(gc[t - 1], gc[t])[0], preds[t].ego[0],
             geo.pose_between(run.camera[t - 1], run.camera[t])[0], nvis[t]) for t in preds]


if __name__ == "__main__":
    with get_context("fork").Pool(2) as pool:
        out = pool.map(task, range(len(seqs)))
    st = np.array([r for o in out for r in o])
    np.save("/tmp/startup_steps.npy", st)
    print(f"{len(seqs)} val sequences, {K} cameras (seed {SEED}), noisy, rollout, {CKPT}")
    print("| frames | steps | true fwd | network | refined | network / true | refined / true |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for lo, hi in [(1, 1), (2, 2), (3, 4), (5, 8), (9, 16), (17, 999)]:
        m = (st[:, 1] >= lo) & (st[:, 1] <= hi)
        tr, nw, rf = st[m, 2].mean(), st[m, 3].mean(), st[m, 4].mean()
        print(f"| {lo}-{hi} | {m.sum()} | {tr:.3f} | {nw:.3f} | {rf:.3f} | {nw / tr:.3f} | "
              f"{rf / tr:.3f} |")
    print("\nby people in view at t (frames 5 on): ratios of the summed forward steps")
    print("| people in view | steps | network / true | refined / true |")
    print("|---|---:|---:|---:|")
    for lo, hi in [(0, 0), (1, 2), (3, 9), (10, 999)]:
        m = (st[:, 5] >= lo) & (st[:, 5] <= hi) & (st[:, 1] >= 5)
        print(f"| {lo}-{hi} | {m.sum()} | {st[m, 3].sum() / st[m, 2].sum():.3f} | "
              f"{st[m, 4].sum() / st[m, 2].sum():.3f} |")
