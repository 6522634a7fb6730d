"""Val-only probe of the rollout's camera error (issue "Absolute motion"): where it comes from
and what a post-hoc correction of the step length could give. Network alone (refine-off).

Val parts of the three training scenes, noisy, each sequence rendered with one of K random
cameras (height 0.8-2.2 m, HFOV 60-130 deg, four image sizes). Prints dt / dx of the network,
of oracle re-integrations (true step length, true yaw, both) and of candidate corrections.

    python scripts/absmotion_probe.py --cameras 8 [--out runs/probe.npz]
    python scripts/absmotion_probe.py --cameras 8 --part test --scenes zara1 students001

Rows: ``network`` (its rollout as is); ``true length`` / ``true yaw`` / ``true both``: its
per-step camera motions re-integrated with the step length / the yaw increment / both replaced
by the truth (the first is the oracle of the camera speed: the common velocity's size), the
pedestrians moved with the corrected camera (their positions relative to it kept).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from hybrid_vb import geometry as geo
from hybrid_vb.data.eth_ucy import TRAIN_SCENES
from hybrid_vb.data.render import RenderConfig, random_cameras, render_scene
from hybrid_vb.metrics import gt_in_first_camera
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.model.rollout import rollout_sequences


def val_sequences(k: int, seed: int, part: str = "val", scenes=TRAIN_SCENES,
                  condition: str = "noisy"):
    cams = random_cameras(k, seed)
    seqs, cam_of = [], []
    for scene in scenes:
        for c, cam in enumerate(cams):
            cfg = RenderConfig(camera=cam, condition=condition)
            for i, s in enumerate(render_scene(scene, "intra", part, cfg, seed=seed)):
                if i % k == c:
                    seqs.append(s)
                    cam_of.append(c)
    return seqs, np.array(cam_of), cams


def run_pool(fn, tasks, variants, n_seqs: int, jobs: int) -> dict:
    """``fn(task) -> (variant, sequence index, ErrorTerms)`` over ``tasks`` in forked workers;
    per variant, its terms in sequence order."""
    import multiprocessing

    out = {k: [None] * n_seqs for k in variants}
    with multiprocessing.get_context("fork").Pool(jobs) as pool:
        for name, i, t in pool.imap_unordered(fn, tasks, chunksize=4):
            out[name][i] = t
    return out


def print_per_camera(res: dict, cam_of: np.ndarray, n_cams: int) -> None:
    """One markdown row per estimate: pooled dx, dt, in95, then dx / dt per camera."""
    from hybrid_vb.metrics import summarize

    for name, terms in res.items():
        m = summarize(terms)
        per = []
        for c in range(n_cams):
            mc = summarize([terms[i] for i in np.flatnonzero(cam_of == c)])
            per.append(f"{mc['dx']:.2f}/{mc['dt']:.2f}")
        print(f"| {name} | {m['dx']:.3f} | {m['dt']:.3f} | {m.get('in95', float('nan')):.3f} | "
              + " | ".join(per) + " |")


def integrate(steps: np.ndarray) -> np.ndarray:
    cam = np.zeros((steps.shape[0] + 1, 3))
    for t, s in enumerate(steps):
        cam[t + 1] = geo.pose_compose(cam[t], s)
    return cam


def scored(seq, cam_est, cam_new, pos_est):
    """dt of ``cam_new``, dx of the positions moved with the camera correction."""
    cam_gt, pos_gt = gt_in_first_camera(seq)
    dt = np.linalg.norm(cam_new[1:, :2] - cam_gt[1:, :2], axis=-1)
    rel = geo.transform_to(cam_est[:, None, :], pos_est)
    pos_new = geo.transform_from(cam_new[:, None, :], rel)
    use = seq.observed & np.isfinite(pos_new[..., 0])
    dx = np.linalg.norm(pos_new - pos_gt, axis=-1)[use]
    return dt, dx


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--cameras", type=int, default=8)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_i_all_noisy.pt")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--part", default="val")
    p.add_argument("--scenes", nargs="+", default=list(TRAIN_SCENES))
    a = p.parse_args()
    torch.set_num_threads(1)
    model, tcfg, _, _ = load_checkpoint(a.checkpoint)
    seqs, cam_of, cams = val_sequences(a.cameras, a.seed, a.part, a.scenes)
    print(f"{len(seqs)} {a.part} sequences of {', '.join(a.scenes)}, "
          f"{sum(s.T for s in seqs)} frames, cameras:")
    for c in cams:
        print(f"  {c.image_width}x{c.image_height}, {c.hfov_deg:.0f} deg, {c.camera_height:.2f} m")
    raw = rollout_sequences(model, seqs, tcfg.smooth_states)
    rows = {k: ([], []) for k in ("network", "true length", "true yaw", "true both")}
    L_e, L_g, ego_std = [], [], []
    for seq, r in zip(seqs, raw):
        cam = r["camera"]
        cam_gt, _ = gt_in_first_camera(seq)
        e = geo.pose_between(cam[:-1], cam[1:])
        g = geo.pose_between(cam_gt[:-1], cam_gt[1:])
        le, lg = np.linalg.norm(e[:, :2], axis=1), np.linalg.norm(g[:, :2], axis=1)
        L_e.append(le)
        L_g.append(lg)
        ego_std.append(r["ego_std"][1:])
        variants = {"network": e}
        sl = e.copy()
        sl[:, :2] *= (lg / np.maximum(le, 1e-9))[:, None]
        variants["true length"] = sl
        sy = e.copy()
        sy[:, 2] = g[:, 2]
        variants["true yaw"] = sy
        sb = sl.copy()
        sb[:, 2] = g[:, 2]
        variants["true both"] = sb
        for k, st in variants.items():
            dt, dx = scored(seq, cam, integrate(st), r["positions"])
            rows[k][0].append(dt)
            rows[k][1].append(dx)
    print("| re-integration | dt [m] | dx [m] | " + " | ".join(
        f"cam {c} dt / dx" for c in range(len(cams))) + " |")
    print("|---|---:|---:|" + "---:|" * len(cams))
    for k, (dts, dxs) in rows.items():
        per = []
        for c in range(len(cams)):
            sel = np.flatnonzero(cam_of == c)
            per.append(f"{np.concatenate([dts[i] for i in sel]).mean():.2f} / "
                       f"{np.concatenate([dxs[i] for i in sel]).mean():.2f}")
        print(f"| {k} | {np.concatenate(dts).mean():.3f} | {np.concatenate(dxs).mean():.3f} | "
              + " | ".join(per) + " |")
    le, lg = np.concatenate(L_e), np.concatenate(L_g)
    print(f"step length: network mean {le.mean():.3f} m, truth {lg.mean():.3f} m; "
          f"corr {np.corrcoef(le, lg)[0, 1]:.3f}; slope truth~net "
          f"{np.polyfit(le, lg, 1).round(3).tolist()}")
    for lo, hi in ((0, 0.1), (0.1, 0.2), (0.2, 0.3), (0.3, 0.4), (0.4, 0.5), (0.5, 0.6),
                   (0.6, 9)):
        m = (le >= lo) & (le < hi)
        if m.any():
            print(f"  net length [{lo:.1f}, {hi:.1f}): {m.mean():.2%} of steps, truth mean "
                  f"{lg[m].mean():.3f} sd {lg[m].std():.3f}")
    m = lg < 0.08
    print(f"truth standing (< 0.2 m/s): {m.mean():.2%} of steps; net length there "
          f"{le[m].mean():.3f}")
    _persistence_and_visibility(seqs, raw)
    _walking_speed_variants(seqs, raw)
    if a.out:
        np.savez(a.out, le=le, lg=lg, ego_std=np.concatenate(ego_std))


def _forward_errors(seqs, raw):
    out = []
    for seq, r in zip(seqs, raw):
        cam_gt, _ = gt_in_first_camera(seq)
        e = geo.pose_between(r["camera"][:-1], r["camera"][1:])
        g = geo.pose_between(cam_gt[:-1], cam_gt[1:])
        out.append((e[:, 0] - g[:, 0], seq.observed[1:].sum(1)))
    return out


def _persistence_and_visibility(seqs, raw):
    """Autocorrelation of the forward-step error at lags 1, 2, 5 and its size by the number of
    people in view."""
    errs = _forward_errors(seqs, raw)
    for lag in (1, 2, 5):
        pairs = np.concatenate([np.c_[e[:-lag], e[lag:]] for e, _ in errs if len(e) > lag])
        print(f"forward-step error autocorrelation at lag {lag}: "
              f"{np.corrcoef(pairs.T)[0, 1]:.3f}")
    ef = np.concatenate([e for e, _ in errs])
    nv = np.concatenate([v for _, v in errs])
    for lo, hi in ((0, 1), (1, 3), (3, 10), (10, 999)):
        m = (nv >= lo) & (nv < hi)
        if m.any():
            share = (ef[m] ** 2).sum() / (ef ** 2).sum()
            print(f"  {lo}-{hi - 1} in view: {m.mean():.1%} of steps, forward rms "
                  f"{np.sqrt((ef[m] ** 2).mean()):.3f} m, {share:.1%} of the squared error")


def _walking_speed_variants(seqs, raw):
    """dt / dx when the network's step length is replaced by a constant walking step (where
    the network says the camera walks, > 0.15 m) or blended with it."""
    def run(fn):
        dts, dxs = [], []
        for seq, r in zip(seqs, raw):
            e = geo.pose_between(r["camera"][:-1], r["camera"][1:])
            le = np.linalg.norm(e[:, :2], axis=1)
            st = e.copy()
            st[:, :2] *= (fn(le) / np.maximum(le, 1e-9))[:, None]
            dt, dx = scored(seq, r["camera"], integrate(st), r["positions"])
            dts.append(dt)
            dxs.append(dx)
        return np.concatenate(dts).mean(), np.concatenate(dxs).mean()
    for mu in (0.4, 0.5):
        dt, dx = run(lambda le, mu=mu: np.where(le > 0.15, mu, le))
        print(f"constant walking step {mu} m: dt {dt:.3f} dx {dx:.3f}")
    for w in (0.5, 0.7):
        dt, dx = run(lambda le, w=w: np.where(le > 0.15, w * le + (1 - w) * 0.45, le))
        print(f"blend {w} x network + {1 - w:.1f} x 0.45 m: dt {dt:.3f} dx {dx:.3f}")


if __name__ == "__main__":
    main()
