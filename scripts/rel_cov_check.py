"""Val-only check of the covariances of each track relative to its frame's camera (result key
``rel_positions_cov``, the stream's ``FrameEstimate.relative_cov``): the NEES of the position
error in the camera's ground frame, ``e = T_est^-1 p_est - T_gt^-1 p_gt`` at the same frame,
against them. Prints in95 (share with NEES <= 5.991) pooled, per camera, by distance, by people
in view, for tracks seen at the frame and for tracks only predicted (out of view, still in the
state), with the median error and the median std ``sqrt(trace / 2)``.

    python scripts/rel_cov_check.py --cameras 16 --seed 7 --jobs 2 [--estimate batch]

Val parts of the three training scenes, noisy, rollout, the shipped model's online hybrid.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import val_sequences  # noqa: E402

from hybrid_vb import geometry as geo  # noqa: E402
from hybrid_vb import parallel  # noqa: E402
from hybrid_vb.batch import unseen_gap  # noqa: E402
from hybrid_vb.calibration.noise import CHI2_95  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.model.rollout import rollout_sequences  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402


def _setup(model, cfgd, smooth, kind="online"):
    import torch

    torch.set_num_threads(1)
    return {"model": model, "cfg": SmootherConfig.from_dict(cfgd), "smooth": smooth,
            "kind": kind}


def _task(state, seq):
    """Rows (NEES, |e| m, std m, distance m, people in view, seen, the network alone's |e| m,
    frames to the track's nearest box, then the error e (2, m), the covariance C (4, m^2),
    the estimated relative position (2, m), fy (px) and the camera height (m): what
    ``--range-grid`` needs; last, 1 where the batch was not made) of every track with a
    relative covariance and a true position at its frame."""
    kind = state["kind"]  # "online", "smoothed" or "batch"
    r = run_rollout(state["model"], seq, state["cfg"], state["smooth"], batch=kind == "batch",
                    smoothed_cov=kind == "smoothed")
    net = rollout_sequences(state["model"], [seq], state["smooth"])[0]
    C = r.rel_positions_cov
    failed = bool(kind == "batch" and r.batch_failed is not None)
    if kind != "online":  # the batch solve's values and reads (smooth's default estimate; where
        # the batch was not made, the online estimate, as smooth writes it) or the fixed-lag
        # smoothed ones (each frame as it left the window)
        C = r.smoothed_rel_positions_cov
        r.camera, r.positions = r.smoothed_camera, r.smoothed_positions
    ok = np.isfinite(C[..., 0, 0]) & np.isfinite(seq.gt_positions[..., 0])
    t, n = np.nonzero(ok)
    true = geo.transform_to(seq.gt_camera[t], seq.gt_positions[t, n])
    e = geo.transform_to(r.camera[t], r.positions[t, n]) - true
    e_net = geo.transform_to(net["camera"][t], net["positions"][t, n]) - true
    q = np.einsum("ki,kij,kj->k", e, np.linalg.inv(C[t, n]), e)
    dist = np.linalg.norm(geo.transform_to(seq.gt_camera[t], seq.gt_positions[t, n]), axis=-1)
    vis = seq.observed.sum(1)[t]
    gap = np.array([unseen_gap(int(tt), list(np.flatnonzero(seq.observed[:, nn])))
                    for tt, nn in zip(t, n)])
    rel = geo.transform_to(r.camera[t], r.positions[t, n])
    k = len(t)
    return np.c_[q, np.linalg.norm(e, axis=-1), np.sqrt(np.trace(C[t, n], axis1=-2, axis2=-1) / 2),
                 dist, vis, seq.observed[t, n], np.linalg.norm(e_net, axis=-1), gap,
                 e, C[t, n].reshape(k, 4), rel, np.full(k, seq.intrinsics[1, 1]),
                 np.full(k, seq.camera_height), np.full(k, failed)]


def range_term_nees(R: np.ndarray, a: float, m: float = 1.0) -> np.ndarray:
    """NEES of the rows of :func:`_task` with ``SmootherConfig.rel_seen_scale = m`` and
    ``rel_range_px = a`` applied after the fact to the seen tracks (as the smoother does:
    times m, plus the closed form :func:`hybrid_vb.smoother_solve.range_variance`), on rows
    made with both at their defaults."""
    from hybrid_vb.smoother_solve import range_variance

    e, C, rel = R[:, 8:10], R[:, 10:14].reshape(-1, 2, 2).copy(), R[:, 14:16]
    seen = R[:, 5] > 0
    C[seen] = m * C[seen] + range_variance(rel[seen], R[seen, 16], R[seen, 17], a)
    return np.einsum("ki,kij,kj->k", e, np.linalg.inv(C), e)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                   help="override smoother config fields (a float each, true / false for a "
                   "switch), e.g. unseen_scale=4, cov_at_final=true")
    p.add_argument("--estimate", choices=("online", "smoothed", "batch"), default="online",
                   help="the online hybrid (the live API's), the fixed-lag smoothed one or "
                   "the batch (smooth's default)")
    p.add_argument("--range-grid", nargs="*", type=float, default=[], metavar="PX",
                   help="also print in95 of the seen tracks by distance and per camera with "
                        "the range term rel_range_px = PX added after the fact")
    p.add_argument("--seen-scale", nargs="*", type=float, default=[1.0], metavar="M",
                   help="with --range-grid: also multiply the seen tracks' covariances by M "
                        "first (rel_seen_scale; one grid per M)")
    p.add_argument("--unseen-grid", nargs="*", type=float, default=[], metavar="K",
                   help="also print in95 of the tracks out of view with their covariances "
                   "times K (rel_unseen_scale) after the fact, by frames to the nearest box "
                   "and per camera")
    p.add_argument("--load", metavar="NPZ", help="read the rows a --save run wrote (same "
                   "--cameras / --seed / --estimate) instead of running the sequences")
    p.add_argument("--save", metavar="NPZ", help="also write the rows (and each row's camera "
                   "index) to this file")
    p.add_argument("--odometry", choices=("wheel", "gyro"), default=None,
                   help="simulate these readings on every sequence (data build's defaults, "
                   "seed --odometry-seed), which the hybrid then fuses")
    p.add_argument("--odometry-seed", type=int, default=11)
    a = p.parse_args()
    model, tcfg, cal, _ = load_checkpoint(a.checkpoint)
    cfg = SmootherConfig.from_dict(cal["smoother"])
    for kv in a.set:
        k, v = kv.split("=", 1)
        if not hasattr(cfg, k):
            raise SystemExit(f"--set: unknown smoother field {k!r}")
        old = getattr(cfg, k)
        if isinstance(old, bool):  # e.g. cov_at_final=true
            if v.lower() not in ("true", "false", "1", "0"):
                raise SystemExit(f"--set {k}: true or false, not {v!r}")
            setattr(cfg, k, v.lower() in ("true", "1"))
        else:
            setattr(cfg, k, v if isinstance(old, str) else float(v))
    seqs, cam_of, cams = val_sequences(a.cameras, a.seed)
    if a.odometry:
        from hybrid_vb.data.odometry import parse_params, with_odometry

        ocfg = parse_params(None, a.odometry)
        seqs = [with_odometry(s, ocfg, a.odometry_seed) for s in seqs]
    if a.load:
        z = np.load(a.load, allow_pickle=False)
        R, cam = z["rows"], z["camera"]
    else:
        rows = [None] * len(seqs)
        for i, v in parallel.run(_task, seqs, a.jobs, setup=_setup,
                                 setup_args=(model, cfg.to_dict(), tcfg.smooth_states,
                                             a.estimate), ordered=True):
            if isinstance(v, parallel.TaskFailure):
                raise SystemExit(f"sequence {i}: {v.message}")
            rows[i] = v
        cam = np.concatenate([np.full(len(r), cam_of[i]) for i, r in enumerate(rows)])
        R = np.concatenate(rows)
    if a.save:
        np.savez(a.save, rows=R, camera=cam)
    inside = R[:, 0] <= CHI2_95[2]
    if R.shape[1] > 18 and a.estimate == "batch" and (R[:, 18] > 0).any():
        print(f"the batch was not made for {int((R[:, 18] > 0).sum())} of the {len(R)} rows "
              "(their sequences' online estimate stands in, as smooth writes it)")
    print(f"{len(seqs)} val sequences, {a.cameras} cameras (seed {a.seed}), noisy, rollout, "
          f"{a.estimate} hybrid of {a.checkpoint}"
          f"{f', {a.odometry} odometry (seed {a.odometry_seed})' if a.odometry else ''}"
          f"{' with ' + ', '.join(a.set) if a.set else ''}")
    print("| group | positions | in95 | median error [m] | median std [m] | rms error [m] | "
          "network alone: median / rms error [m] |")
    print("|---|---:|---:|---:|---:|---:|---|")

    def row(name, m):
        print(f"| {name} | {m.sum()} | {inside[m].mean():.3f} | {np.median(R[m, 1]):.3f} | "
              f"{np.median(R[m, 2]):.3f} | {np.sqrt((R[m, 1] ** 2).mean()):.3f} | "
              f"{np.median(R[m, 6]):.3f} / {np.sqrt((R[m, 6] ** 2).mean()):.3f} |")

    seen = R[:, 5] > 0
    row("all", np.ones(len(R), bool))
    row("seen at the frame", seen)
    row("only predicted (out of view)", ~seen)
    for lo, hi in [(1, 1), (2, 3), (4, 10**6)]:  # frames to the track's nearest box
        row(f"out of view, {lo}-{hi} frames from a box" if hi < 10**6 else
            f"out of view, {lo}+ frames from a box", ~seen & (R[:, 7] >= lo) & (R[:, 7] <= hi))
    for lo, hi in [(0, 4), (4, 8), (8, 1e9)]:
        row(f"seen, {lo:g}-{hi:g} m away" if hi < 1e9 else f"seen, {lo:g} m and more away",
            seen & (R[:, 3] >= lo) & (R[:, 3] < hi))
    for lo, hi in [(1, 2), (3, 9), (10, 10**6)]:
        row(f"seen, {lo}-{hi} people in view" if hi < 10**6 else f"seen, {lo}+ people in view",
            seen & (R[:, 4] >= lo) & (R[:, 4] <= hi))
    per = np.array([inside[seen & (cam == c)].mean() for c in range(len(cams))])
    print(f"\nseen, per camera: in95 min {per.min():.3f}, median {np.median(per):.3f}, "
          f"max {per.max():.3f}")
    for c, cc in enumerate(cams):
        print(f"  camera {c}: {cc.image_width}x{cc.image_height}, {cc.hfov_deg:.0f} deg, "
              f"{cc.camera_height:.2f} m: {per[c]:.3f}")
    if a.range_grid:
        print("\n| seen scale x, range term [px] (seen tracks) | all | seen | 0-4 m | 4-8 m | "
              "8+ m | per camera min / median / max | "
              "mean distance to 0.95 of the 3 distance groups |")
        print("|---|---:|---:|---:|---:|---:|---|---:|")
    groups = [(0, 4), (4, 8), (8, 1e9)]
    for m, px in ((m, px) for m in a.seen_scale for px in a.range_grid):
        ins = range_term_nees(R, px, m) <= CHI2_95[2]
        g = [ins[seen & (R[:, 3] >= lo) & (R[:, 3] < hi)].mean() for lo, hi in groups]
        pc = np.array([ins[seen & (cam == c)].mean() for c in range(len(cams))])
        print(f"| {m:g} x, {px:g} | {ins.mean():.3f} | {ins[seen].mean():.3f} | {g[0]:.3f} | "
              f"{g[1]:.3f} | {g[2]:.3f} | {pc.min():.3f} / {np.median(pc):.3f} / {pc.max():.3f} | "
              f"{np.mean(np.abs(np.array(g) - 0.95)):.3f} |")

    if a.unseen_grid:
        print("\n| out of view x K | out of view | 1 / 2-3 / 4+ frames from a box | "
              "per camera min - max |")
        print("|---|---:|---|---|")
    for k in a.unseen_grid:
        ins = R[~seen, 0] / k <= CHI2_95[2]
        gap, cu = R[~seen, 7], cam[~seen]
        b = [ins[(gap >= lo) & (gap <= hi)].mean() for lo, hi in [(1, 1), (2, 3), (4, 10**6)]]
        pc = [ins[cu == c].mean() for c in np.unique(cu)]
        print(f"| {k:g} | {ins.mean():.3f} | {b[0]:.3f} / {b[1]:.3f} / {b[2]:.3f} | "
              f"{min(pc):.3f} - {max(pc):.3f} |")


if __name__ == "__main__":
    main()
