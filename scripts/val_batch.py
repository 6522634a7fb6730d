"""Val-only: online vs fixed-lag smoothed vs batch (``smooth --estimate batch``), each with
today's smoother and with the speed prior (factors/speed_prior.py), against refine-off, on the
val parts of the three training scenes rendered with K random cameras (absmotion_probe's
draw). Prints dx / dt / in95 pooled with the paired-bootstrap ratio to refine-off, and dx / dt
per camera.

    python scripts/val_batch.py --cameras 16 --jobs 2
    python scripts/val_batch.py --checkpoint NEW.pt --baseline OLD.pt --variants today

``--baseline``: the refine-off every ratio is taken to is that checkpoint's network alone
(default: the ``--checkpoint`` itself); the row ``network`` is then ``--checkpoint``'s.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import print_per_camera, val_sequences  # noqa: E402

from hybrid_vb import parallel  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.metrics import error_terms, ratio_interval, summarize  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.model.rollout import rollout_sequences  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402

SPEED = (0.14, 0.03, 0.44, 0.26)  # the speed prior's best val setting (docs/RESULTS.md)


def _setup(models, seqs):
    torch.set_num_threads(1)
    return {"models": models, "seqs": seqs}


def _task(state, task):
    name, cfgd, i, batch = task
    seq = state["seqs"][i]
    model, smooth = state["models"]["compare" if name == "compare" else ""]
    run = run_rollout(model, seq, SmootherConfig.from_dict(cfgd), smooth,
                      smoothed_cov=not batch, batch=batch)

    def terms(cam, pos, cov, cam_cov=None):
        return error_terms(seq, cam, pos, "rollout", cov, cam_cov)

    if batch:
        return {f"{name}, batch": terms(run.smoothed_camera, run.smoothed_positions,
                                        run.smoothed_positions_cov, run.smoothed_camera_cov)}
    return {f"{name}, online": terms(run.camera, run.positions, run.positions_cov,
                                     run.camera_cov),
            f"{name}, smoothed": terms(run.smoothed_camera, run.smoothed_positions,
                                       run.smoothed_positions_cov, run.smoothed_camera_cov)}


def cameras_below(a: list, b: list, key: str, cam_of: np.ndarray, n_cams: int) -> int:
    """On how many cameras the pooled ``key`` of terms ``a`` is below that of ``b`` (paired
    lists, ``cam_of[i]`` the camera of sequence i)."""
    return sum(summarize([a[i] for i in np.flatnonzero(cam_of == c)])[key]
               < summarize([b[i] for i in np.flatnonzero(cam_of == c)])[key]
               for c in range(n_cams))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--part", default="val")
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_i_all_noisy.pt")
    p.add_argument("--baseline", default=None, help="checkpoint of the refine-off reference")
    p.add_argument("--calibration-from", default=None, metavar="CKPT",
                   help="take the smoother calibration from this checkpoint (default: "
                   "--checkpoint's own)")
    p.add_argument("--other-calibration", default=None, metavar="CKPT",
                   help="add the variant 'other calibration': the smoother as calibrated in "
                   "CKPT (the same network, e.g. a re-calibrated copy), paired with 'today'")
    p.add_argument("--compare", default=None, metavar="CKPT",
                   help="add the variant 'compare': another checkpoint's own network and "
                   "calibration on the same sequences, paired with 'today'")
    p.add_argument("--variants", nargs="+", default=["today", "speed tracks", "speed both"])
    p.add_argument("--kinds", nargs="*", default=["online", "batch"],
                   choices=("online", "batch"),
                   help="online: one run giving the online and the fixed-lag estimates; "
                   "batch: one run giving the batch estimate; none: the networks alone")
    a = p.parse_args()
    torch.set_num_threads(1)
    model, tcfg, calib, _ = load_checkpoint(a.checkpoint)
    if a.calibration_from:
        calib = load_checkpoint(a.calibration_from)[2]
    if a.kinds and "smoother" not in calib:
        raise SystemExit(f"{a.checkpoint} carries no smoother calibration; run "
                         "python -m hybrid_vb.calibration on it or pass --calibration-from")
    seqs, cam_of, cams = val_sequences(a.cameras, a.seed, a.part)
    base = SmootherConfig.from_dict(calib.get("smoother", {}))
    variants = {"today": base,
                "speed tracks": replace(base, speed_prior=SPEED, speed_on="tracks"),
                "speed both": replace(base, speed_prior=SPEED, speed_on="both")}
    for walk in (0.003, 0.01, 0.03):  # the common-velocity drift as a graph variable
        g = replace(base, drift_mode="graph", drift_walk=walk)
        variants[f"drift graph {walk}"] = g
        variants[f"drift graph {walk} + speed tracks"] = replace(g, speed_prior=SPEED,
                                                                 speed_on="tracks")
        variants[f"drift graph {walk} + speed both"] = replace(g, speed_prior=SPEED,
                                                               speed_on="both")
    for mult in (0.5, 2.0) if base.cam_accel_sigma else ():  # the camera's CV prior
        cam = tuple(mult * v for v in base.cam_accel_sigma)
        variants[f"cam accel x{mult} + speed tracks"] = replace(
            base, cam_accel_sigma=cam, speed_prior=SPEED, speed_on="tracks")
    ego = np.broadcast_to(np.asarray(base.ego_scale, float), (3,))
    for k in (3.0, 10.0):  # the network's forward step trusted less (its error persists)
        variants[f"ego forward x{k:g} + speed tracks"] = replace(
            base, ego_scale=(ego[0] * k, ego[1], ego[2]), speed_prior=SPEED, speed_on="tracks")
    variants["speed tracks, no drift ramp"] = replace(base, speed_prior=SPEED, speed_on="tracks",
                                                      drift_sigma=None)
    # the batch's covariances from a graph that holds the common drift (batch.drift_graph):
    # its prior std times m, the speed prior's stds there times k
    for m in (0.5, 1.0, 2.0):
        for k in (1.0, 2.0, 4.0, 8.0):
            variants[f"drift in graph x{m:g} speed x{k:g}"] = replace(
                base, batch_drift="graph", drift_sigma=m * (base.drift_sigma or 0.0),
                batch_drift_speed_scale=k)
    for sd in (0.01, 0.02, 0.03, 0.05):  # ... its std in m per step, the same on every step
        for k in (1.0, 2.0, 4.0):
            variants[f"drift in graph {sd:g}/step speed x{k:g}"] = replace(
                base, batch_drift="graph", batch_drift_sigma=sd, batch_drift_speed_scale=k)
    for name, v in list(variants.items()):  # ... in the previous camera's frame
        if name.startswith("drift in graph"):
            variants[name.replace("drift in graph", "body drift")] = replace(
                v, batch_drift_frame="body")
    variants["drift ramp"] = replace(base, batch_drift="ramp")
    # ... or a drift velocity that walks from step to step (batch.walk_graph): prior std s0,
    # walk w (m per step), the speed prior's stds there times k
    for s0 in (0.05, 0.1, 0.2, 0.4):
        for w in (0.01, 0.02, 0.05, 0.1, 0.2):
            for k in (1.0, 4.0, 16.0, 1000.0):
                variants[f"drift walk {s0:g}/{w:g} speed x{k:g}"] = replace(
                    base, batch_drift="walk", batch_drift_sigma=s0, batch_drift_walk=w,
                    batch_drift_speed_scale=k)
    for s0 in (0.5, 1.0, 1.5, 2.0, 3.0):  # ... in units of each step's network ego-motion std
        for w in (0.1, 0.2, 0.5, 1.0, 1.5, 2.0):
            for k in (1.0, 4.0, 16.0, 1000.0):
                variants[f"drift walk net {s0:g}/{w:g} speed x{k:g}"] = replace(
                    base, batch_drift="walk", batch_drift_sigma=s0, batch_drift_walk=w,
                    batch_drift_speed_scale=k, batch_drift_walk_clock="network")
    for s0 in (1.0, 1.5, 2.0):  # ... times hypot(floor, that std): a floor in m per step
        for w in (1.0, 1.5):
            for f in (0.01, 0.02, 0.03, 0.05):
                variants[f"drift walk net {s0:g}/{w:g} floor {f:g} speed x1000"] = replace(
                    base, batch_drift="walk", batch_drift_sigma=s0, batch_drift_walk=w,
                    batch_drift_speed_scale=1000.0, batch_drift_walk_clock="network",
                    batch_drift_walk_floor=f)
    for k in (10.0, 100.0):  # the ego-motion trusted less where nobody is in view
        variants[f"ego empty x{k:g} + speed tracks"] = replace(
            base, ego_scale_empty=k, speed_prior=SPEED, speed_on="tracks")
    for sw in (0.19, 0.35):
        variants[f"speed tracks walk {sw}"] = replace(
            base, speed_prior=(SPEED[0], SPEED[1], SPEED[2], sw), speed_on="tracks")
    for m in (0.25, 0.5, 2.0, 3.0):  # the learned priors' scales, together
        variants[f"scales x{m:g}"] = replace(base, ego_scale=tuple(m * ego),
                                             rel_scale=m * base.rel_scale,
                                             vel_scale=m * base.vel_scale)
    for m in (0.5, 2.0, 4.0):  # one kind at a time
        variants[f"rel x{m:g}"] = replace(base, rel_scale=m * base.rel_scale)
        variants[f"vel x{m:g}"] = replace(base, vel_scale=m * base.vel_scale)
        variants[f"ego x{m:g}"] = replace(base, ego_scale=tuple(m * ego))
    for m in (0.1, 0.15, 0.25, 0.35, 0.5, 0.7, 2.0):  # the pedestrians' constant-velocity prior
        variants[f"accel x{m:g}"] = replace(base, accel_sigma=m * base.accel_sigma)
        variants[f"accel x{m:g}, ego x2"] = replace(base, accel_sigma=m * base.accel_sigma,
                                                   ego_scale=tuple(2.0 * ego))
    for m in (2.0, 4.0):  # the reprojection factors trusted less
        variants[f"pixel x{m:g}"] = replace(base, pixel_sigma=m * base.pixel_sigma)
    for k in (10.0, 100.0, 1e4):  # the ego-motion trusted less where nobody is in view
        variants[f"empty x{k:g}"] = replace(base, ego_scale_empty=k)
        variants[f"empty forward x{k:g}"] = replace(base, ego_scale_empty=(k, 1.0, 1.0))
        variants[f"empty yaw x{k:g}"] = replace(base, ego_scale_empty=(1.0, 1.0, k))
    for k in (4.0, 10.0, 16.0):  # the network's extrapolation of tracks out of view
        variants[f"unseen x{k:g}"] = replace(base, unseen_scale=k)
    # the reprojection through the box's bottom centre (on the ground: no height needed) instead
    # of its half-height point at the track's estimated height
    variants["foot"] = replace(base, reproject="foot")
    for m in (1.2, 1.5, 2.0):
        variants[f"foot pixel x{m:g}"] = replace(base, reproject="foot",
                                                 pixel_sigma=m * base.pixel_sigma)
    # the network's relative positions held against camera t (T^-1 p, blind to the common
    # velocity like a box) instead of t - 1: its common velocity stated once, by the ego-motion
    cur = replace(base, rel_anchor="current")
    variants["anchor current"] = cur
    for m in (0.25, 0.5, 2.0):
        variants[f"anchor current, rel x{m:g}"] = replace(cur, rel_scale=m * base.rel_scale)
    for m in (4.0, 8.0, 16.0):
        variants[f"anchor current, vel x{m:g}"] = replace(cur, vel_scale=m * base.vel_scale)
    variants["anchor current, no velocity prior"] = replace(cur, velocity_prior=False)
    for m in (2.0, 4.0):
        variants[f"anchor current, ego forward x{m:g}"] = replace(
            cur, ego_scale=(ego[0] * m, ego[1], ego[2]))
    variants["no camera prior"] = replace(base, cam_accel_sigma=None)
    variants["no velocity prior"] = replace(base, velocity_prior=False)
    variants["vel x8"] = replace(base, vel_scale=8 * base.vel_scale)
    variants["feedback refined"] = replace(base, feedback="refined")
    variants["guarded"] = replace(base, batch_solve="guarded")  # the batch solve checked per step
    variants["best"] = replace(base, batch_solve="best")  # plain GN, its lowest-error iterate
    for m in (0.25, 0.5, 2.0, 4.0):  # the constant-velocity prior again, with the converged solve
        variants[f"guarded, accel x{m:g}"] = replace(base, batch_solve="guarded",
                                                     accel_sigma=m * base.accel_sigma)
    variants["stop"] = replace(base, batch_solve="stop")  # ... the best iterate at the first rise
    # the batch's stationary pass (hybrid_vb/stationary.py): "still W/SPEED/SIGMA"
    for st in ((4, 0.02, 0.02), (4, 0.04, 0.03), (8, 0.02, 0.01), (4, 0.02, 0.05)):
        variants["still " + "/".join(f"{x:g}" for x in st)] = replace(base, batch_stationary=st)
    # the batch's constant-velocity factors under Huber's kernel (hybrid_vb/robust_cv.py)
    for hb in ((0.05, 1.5, 2), (0.025, 1.5, 2), (0.05, 1.5, 1), (0.035, 1.5, 2), (0.025, 1.0, 2),
               (0.025, 2.0, 2)):
        variants["huber " + "/".join(f"{x:g}" for x in hb)] = replace(base,
                                                                     batch_accel_huber=hb)
    # ... with the speed prior in the online window: its pull on the common velocity reaches
    # the network's next input state
    variants["feedback refined + speed tracks"] = replace(base, feedback="refined",
                                                          speed_prior=SPEED, speed_on="tracks")
    for c in (0.2, 0.4):  # the learned priors' common error counted once
        variants[f"corr {c:g}"] = replace(base, rel_corr=c, vel_corr=c)
    if a.variants:
        missing = [v for v in a.variants if v not in variants]
        if missing:
            raise SystemExit(f"unknown variants {missing}; known: {list(variants)}")
        variants = {k: variants[k] for k in a.variants}
    models = {"": (model, tcfg.smooth_states)}
    if a.compare:
        cm, ccfg, ccal, _ = load_checkpoint(a.compare)
        models["compare"] = (cm, ccfg.smooth_states)
        variants["compare"] = SmootherConfig.from_dict(ccal["smoother"])
    if a.other_calibration:
        variants["other calibration"] = SmootherConfig.from_dict(
            load_checkpoint(a.other_calibration)[2]["smoother"])
    def network(m, smooth):
        return [error_terms(s, r["camera"], r["positions"], "rollout", r["positions_cov"],
                            r.get("camera_cov"))
                for s, r in zip(seqs, rollout_sequences(m, seqs, smooth))]

    res = {"refine-off": network(model, tcfg.smooth_states)}
    if a.baseline:
        bm, bcfg, _, _ = load_checkpoint(a.baseline)
        res = {"refine-off": network(bm, bcfg.smooth_states), "network": res["refine-off"]}
    tasks = [(k, v.to_dict(), i, b) for k, v in variants.items()
             for b in [kind == "batch" for kind in a.kinds] for i in range(len(seqs))]
    got: dict[str, list] = {}
    for j, out in parallel.run(_task, tasks, a.jobs, setup=_setup,
                               setup_args=(models, seqs)):
        if isinstance(out, parallel.TaskFailure):
            raise SystemExit(f"task {tasks[j][:3]}: {out.message}")
        i = tasks[j][2]
        for row, t in out.items():
            got.setdefault(row, [None] * len(seqs))[i] = t
    res.update({k: got[k] for k in sorted(got, key=lambda r: (r.split(",")[0] != "today", r))})
    if a.baseline:
        print(f"refine-off: {a.baseline} alone; every other row: {a.checkpoint}")
    print(f"{len(seqs)} val sequences, {len(cams)} random cameras; dx / dt / in95 pooled, then "
          "dx / dt per camera")
    print_per_camera(res, cam_of, len(cams))
    print("\nin95 of the positions / the camera's position / its yaw, pooled; per camera: "
          "lowest, highest, mean distance to 0.95")
    for name, terms in res.items():
        m = summarize(terms)
        per = [summarize([terms[i] for i in np.flatnonzero(cam_of == c)])
               for c in range(len(cams))]
        cells = []
        for key in ("in95", "camera_in95", "yaw_in95"):
            v = np.array([q[key] for q in per], float)
            v = v[np.isfinite(v)]
            if v.size:
                cells.append(f"{key} {m[key]:.3f} [{v.min():.3f}, {v.max():.3f}] "
                             f"off {np.abs(v - 0.95).mean():.3f}")
        if cells:
            print(f"| {name} | " + " | ".join(cells) + " |")
    scenes = sorted({str(q.scene) for q in seqs})
    print("\nin95 of the positions per training scene (" + " / ".join(scenes) + ")")
    for name, terms in res.items():
        v = [summarize([t for t, q in zip(terms, seqs) if str(q.scene) == sc]).get(
            "in95", float("nan")) for sc in scenes]
        if np.isfinite(v).any():
            print(f"| {name} | " + " / ".join(f"{x:.3f}" for x in v) + " |")
    print("\nratio to refine-off (95 % paired bootstrap over sequences):")
    for name, terms in res.items():
        if name == "refine-off":
            continue
        cells = []
        for key in ("dx", "dt"):
            r, lo, hi = ratio_interval(terms, res["refine-off"], key)
            cells.append(f"{key} {r:.3f} [{lo:.3f}, {hi:.3f}]")
        for key in ("dx", "dt"):  # cameras on which it is below refine-off
            below = cameras_below(terms, res["refine-off"], key, cam_of, len(cams))
            cells.append(f"{key} below off on {below}/{len(cams)} cameras")
        print(f"| {name} | " + " | ".join(cells) + " |")
    # each variant's batch against its online estimate, paired
    both = [(f"{v}, batch", f"{v}, online") for v in variants]
    both = [(b, o) for b, o in both if b in res and o in res]
    if both:
        print("\nbatch / online of the same variant (95 % paired bootstrap):")
    for b, o in both:
        cells = [f"{key} {r:.3f} [{lo:.3f}, {hi:.3f}]" for key in ("dx", "dt")
                 for r, lo, hi in [ratio_interval(res[b], res[o], key)]]
        below = [cameras_below(res[b], res[o], key, cam_of, len(cams)) for key in ("dx", "dt")]
        print(f"| {b} / online | " + " | ".join(cells)
              + f" | below on {below[0]} / {below[1]} of {len(cams)} cameras (dx / dt) |")
    # every other variant against today's estimate of the same kind ("X, online" / "today,
    # online"), paired
    pairs = [(n, f"today, {n.rsplit(', ', 1)[-1]}") for n in res if not n.startswith("today, ")]
    pairs = [(n, ref) for n, ref in pairs if ref in res]
    if pairs:
        print("\nratio to today's estimate of the same kind (95 % paired bootstrap):")
    for name, ref in pairs:
        cells = [f"{key} {r:.3f} [{lo:.3f}, {hi:.3f}]"
                 for key in ("dx", "dt")
                 for r, lo, hi in [ratio_interval(res[name], res[ref], key)]]
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
