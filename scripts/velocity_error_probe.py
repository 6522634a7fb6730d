"""Val-only probe (issue "Absolute motion"): the network's per-track velocity errors against its
own ego-motion error, by track age, in the shipped model's rollout (refine on; with
``feedback="network"`` the predictions are the network's own). Prints the mean forward step
(true, network, refined) and, per age bin, the mean velocity and ego errors and their difference
(camera frame of t - 1, m per step).

    python scripts/velocity_error_probe.py 8     # val, 8 random cameras (seed 7), noisy

Writes /tmp/velrows.npy and /tmp/steps.npy (one row per observed track-step / per step).
"""

import sys
from multiprocessing import get_context

import numpy as np
import torch

sys.path.insert(0, "scripts")
from absmotion_probe import val_sequences

from hybrid_vb import geometry as geo
from hybrid_vb.hybrid import run_rollout
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.smoother import SmootherConfig

torch.set_num_threads(1)
K = int(sys.argv[1]) if len(sys.argv) > 1 else 8
seqs, cam_of, cams = val_sequences(K, 7)
model, cfg, cal, _ = load_checkpoint("hybrid_vb/checkpoints/vb_r_all_noisy.pt")
scfg = SmootherConfig.from_dict(cal["smoother"])


def task(i):
    seq = seqs[i]
    rows = []
    preds = {}
    run = run_rollout(model, seq, scfg, on_prediction=lambda t, p: preds.__setitem__(t, p))
    gc, gp = seq.gt_camera, seq.gt_positions
    obs = np.isfinite(seq.boxes[..., 0])
    age = np.cumsum(obs, 0)
    for t, p in preds.items():
        st = geo.pose_between(gc[t - 1], gc[t])
        ee = p.ego - st
        R = geo.rot2(gc[t - 1, 2])
        for n in np.flatnonzero(p.active):
            if not (np.isfinite(gp[t, n, 0]) and np.isfinite(gp[t - 1, n, 0])):
                continue
            tv = R.T @ (gp[t, n] - gp[t - 1, n])
            ve = p.vel[n] - tv
            rows.append(
                (
                    i,
                    t,
                    n,
                    age[t, n],
                    obs[t, n],
                    ee[0],
                    ee[1],
                    ee[2],
                    ve[0],
                    ve[1],
                    st[0],
                    p.ego[0],
                    np.sqrt(p.vel_cov[n, 0, 0]),
                    np.sqrt(p.ego_cov[0, 0]),
                    tv[0],
                    p.vel[n, 0],
                )
            )
    # also refined vs net step
    return rows, [
        (
            i,
            t,
            geo.pose_between(run.camera[t - 1], run.camera[t])[0],
            preds[t].ego[0],
            geo.pose_between(gc[t - 1], gc[t])[0],
        )
        for t in preds
    ]


with get_context("fork").Pool(2) as pool:
    out = pool.map(task, range(len(seqs)))
rows = np.array([r for o in out for r in o[0]])
st = np.array([r for o in out for r in o[1]])
np.save("/tmp/velrows.npy", rows)
np.save("/tmp/steps.npy", st)
print("n rows", len(rows), "n steps", len(st))
print(f"step forward: true mean {st[:, 4].mean():.3f} net {st[:, 3].mean():.3f} "
      f"ref {st[:, 2].mean():.3f}")
print(f"ego err fwd mean {rows[:, 5].mean():.4f} (per frame, weighted by tracks)")
for lo, hi in [(1, 1), (2, 2), (3, 4), (5, 8), (9, 999)]:
    m = (rows[:, 3] >= lo) & (rows[:, 3] <= hi) & (rows[:, 4] > 0)
    print(
        f"age {lo}-{hi}: n {m.sum()} velerr x mean {rows[m, 8].mean():.4f} "
        f"y {rows[m, 9].mean():.4f}  ego err x {rows[m, 5].mean():.4f}  "
        f"diff(vel-ego) {np.mean(rows[m, 8] - rows[m, 5]):.4f} "
        f"rms {np.sqrt(np.mean((rows[m, 8] - rows[m, 5]) ** 2)):.3f} "
        f"vel sd pred {np.median(rows[m, 12]):.3f} "
        f"rms velerr {np.sqrt(np.mean(rows[m, 8] ** 2)):.3f}"
    )
m = rows[:, 4] == 0
print(f"unseen: n {m.sum()} velerr x {rows[m, 8].mean():.4f} ego {rows[m, 5].mean():.4f}")
