"""Val-only probe (issue "Absolute motion"): are the camera steps of a rollout restarted at
frame s (state = frame s's back-projection, as at frame 0) better than those of the one long
rollout, and does fusing rollouts started at different frames lower the camera error?

The rollout's forward-step error is persistent (autocorrelation 0.87 at one step, RESULTS
"where the rollout's error comes from"): it lives in the state the network carries. A rollout
restarted at s carries none of it, but knows no velocity either. For every step k -> k + 1 of
every val sequence, rollouts started at s = k - a for ages a = 0 .. A - 1 give a step; this
prints the per-age forward / yaw step errors beside the long rollout's at the same steps, then
dt / dx of cameras re-integrated from fused steps (the pedestrians moved with the camera,
their positions relative to it kept).

    python scripts/restart_probe.py 16 7     # val, 16 random cameras (seed 7), noisy
    python scripts/restart_probe.py 16 8 --ages 8

A re-integration of network steps: nothing is re-run from the fused state.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np
import torch

sys.path.insert(0, "scripts")
from absmotion_probe import integrate, scored, val_sequences  # noqa: E402

from hybrid_vb import geometry as geo  # noqa: E402
from hybrid_vb.metrics import gt_in_first_camera, ratio_interval  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.model.rollout import rollout_sequences  # noqa: E402


class _T:  # per-sequence error terms for metrics.ratio_interval
    def __init__(self, dt, dx):
        self.dt, self.dx = dt, dx


def sliced(seq, s: int, n: int):
    """Frames ``s .. s + n - 1`` of ``seq`` as a sequence of its own (no odometry)."""
    e = s + n
    return dataclasses.replace(
        seq, boxes=seq.boxes[s:e],
        gt_camera=None if seq.gt_camera is None else seq.gt_camera[s:e],
        gt_positions=None if seq.gt_positions is None else seq.gt_positions[s:e],
        frame_ids=None if seq.frame_ids is None else seq.frame_ids[s:e],
        odometry=None, odometry_sigma=None, extras={})


def restarted_steps(model, seqs, ages: int, smooth_states: bool) -> list[np.ndarray]:
    """Per sequence, ``steps`` (T - 1, ages, 3): step k from the rollout started at k - a
    (NaN where k - a < 0)."""
    jobs, where = [], []
    for i, seq in enumerate(seqs):
        for s in range(seq.T - 1):
            n = min(ages + 1, seq.T - s)
            jobs.append(sliced(seq, s, n))
            where.append((i, s))
    raw = rollout_sequences(model, jobs, smooth_states)
    out = [np.full((s.T - 1, ages, 3), np.nan) for s in seqs]
    for (i, s), r in zip(where, raw):
        st = geo.pose_between(r["camera"][:-1], r["camera"][1:])
        for a in range(len(st)):
            out[i][s + a, a] = st[a]
    return out


def main():
    p = argparse.ArgumentParser()
    p.add_argument("cameras", type=int, nargs="?", default=16)
    p.add_argument("seed", type=int, nargs="?", default=7)
    p.add_argument("--ages", type=int, default=10)
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    a = p.parse_args()
    torch.set_num_threads(1)
    seqs, cam_of, _ = val_sequences(a.cameras, a.seed)
    model, tcfg, _, _ = load_checkpoint(a.checkpoint)
    raw = rollout_sequences(model, seqs, tcfg.smooth_states)
    rs = restarted_steps(model, seqs, a.ages, tcfg.smooth_states)
    A = a.ages
    err_age = [[] for _ in range(A)]  # (forward err restarted, forward err long, yaw r, yaw l)
    variants = {"long rollout (network)": None}
    for R in (2, 4, 8):
        if R <= A:
            variants[f"restarted every {R} frames, chained"] = ("chain", R)
    for L in (2, 3, 5, A):
        if L <= A:
            variants[f"mean of the rollouts started at k-{L - 1}..k"] = ("mean", L)
    for L in (3, A):
        if L <= A:
            variants[f"long rollout + mean of ages 0..{L - 1}, half each"] = ("half", L)
    res = {k: [] for k in variants}
    for seq, r, st in zip(seqs, raw, rs):
        cam_gt, _ = gt_in_first_camera(seq)
        true = geo.pose_between(cam_gt[:-1], cam_gt[1:])
        long = geo.pose_between(r["camera"][:-1], r["camera"][1:])
        for k in range(len(long)):
            for age in range(min(A, k + 1)):
                x = st[k, age]
                err_age[age].append((x[0] - true[k, 0], long[k, 0] - true[k, 0],
                                     x[2] - true[k, 2], long[k, 2] - true[k, 2]))
        for name, v in variants.items():
            if v is None:
                steps = long
            elif v[0] == "chain":
                steps = np.stack([st[k, k % v[1]] for k in range(len(long))])
            elif v[0] == "mean":
                steps = np.nanmean(st[:, :v[1]], axis=1)
            else:
                steps = 0.5 * long + 0.5 * np.nanmean(st[:, :v[1]], axis=1)
            dt, dx = scored(seq, r["camera"], integrate(steps), r["positions"])
            res[name].append(_T(dt, dx))
    print(f"{len(seqs)} val sequences, {a.cameras} cameras (seed {a.seed}), noisy, "
          f"{a.checkpoint} alone; rollouts restarted at every frame, up to {A} steps each")
    print("\n| age of the restarted rollout (steps since its start) | steps | forward rms "
          "restarted / long | forward bias restarted / long | yaw rms restarted / long |")
    print("|---|---:|---|---|---|")
    for age in range(A):
        e = np.array(err_age[age])
        rms = np.sqrt((e ** 2).mean(0))
        print(f"| {age} | {len(e)} | {rms[0]:.3f} / {rms[1]:.3f} | {e[:, 0].mean():+.3f} / "
              f"{e[:, 1].mean():+.3f} | {rms[2]:.4f} / {rms[3]:.4f} |")
    base = res["long rollout (network)"]
    print("\n| camera from the steps of | dt | dx | dt / network | dx / network | cameras "
          "below on dt |")
    print("|---|---:|---:|---|---|---:|")
    for name, terms in res.items():
        dt = float(np.concatenate([x.dt for x in terms]).mean())
        dx = float(np.concatenate([x.dx for x in terms]).mean())
        r1 = ratio_interval(terms, base, "dt")
        r2 = ratio_interval(terms, base, "dx")
        below = 0
        for c in range(a.cameras):
            sel = np.flatnonzero(cam_of == c)
            below += (np.concatenate([terms[i].dt for i in sel]).mean()
                      < np.concatenate([base[i].dt for i in sel]).mean())
        print(f"| {name} | {dt:.3f} | {dx:.3f} | x{r1[0]:.3f} [{r1[1]:.3f}, {r1[2]:.3f}] | "
              f"x{r2[0]:.3f} [{r2[1]:.3f}, {r2[2]:.3f}] | {below}/{a.cameras} |")


if __name__ == "__main__":
    main()
