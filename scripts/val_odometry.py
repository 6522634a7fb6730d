"""Val-only: the hybrid with odometry (FORMAT.md 'odometry') in several smoother settings,
against the network alone, dead reckoning and the hybrid without odometry. Val parts of the
three training scenes, each sequence rendered with one of K random cameras
(scripts/absmotion_probe.py), readings simulated with --odometry-seed (tune on one seed, check
on another).

    python scripts/val_odometry.py --kind wheel --cameras 8 --jobs 2
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import print_per_camera, run_pool, val_sequences  # noqa: E402
from state_guides import odometry_guide, truth_guide  # noqa: E402

from hybrid_vb.batch import BATCH_SPEED_ON, BATCH_SPEED_PRIOR  # noqa: E402
from hybrid_vb.data.odometry import parse_params, with_odometry  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.metrics import error_terms, ratio_interval, summarize  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.model.rollout import rollout_sequences  # noqa: E402
from hybrid_vb.odometry import dead_reckoning, place_on  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402

G: dict = {}


def _one(args):
    torch.set_num_threads(1)
    name, cfgd, i, use_odo = args
    seq = G["seqs"][i]
    model, smooth = G["models"][name.split(": ", 1)[0] if ": " in name else ""]
    # ", state odometry" / ", state truth": the network's input state re-anchored on the
    # odometry's camera / the true one every frame (scripts/state_guides.py)
    # (", state truth step" / ", state truth tracks": only the camera's last step / only the
    # pose with the tracks re-anchored)
    guide = (odometry_guide(seq) if ", state odometry" in name else
             truth_guide(seq, ("step",)) if ", state truth step" in name else
             truth_guide(seq, ("tracks",)) if ", state truth tracks" in name else
             truth_guide(seq) if ", state truth" in name else None)
    if not use_odo:
        seq = replace(seq, odometry=None, odometry_sigma=None)
    batch = name.endswith(", batch")
    # ", no speed": the batch without its absolute-motion prior (batch.BATCH_SPEED_PRIOR)
    run = run_rollout(model, seq, SmootherConfig.from_dict(cfgd), smooth, batch=batch,
                      guide=guide, batch_speed_prior=", no speed" not in name)
    if batch:  # the batch solve of the whole sequence (smooth --estimate batch)
        return name, i, error_terms(seq, run.smoothed_camera, run.smoothed_positions,
                                    "rollout", run.smoothed_positions_cov,
                                    run.smoothed_camera_cov)
    return name, i, error_terms(seq, run.camera, run.positions, "rollout", run.positions_cov,
                                run.camera_cov)


def variants(base: SmootherConfig, names=None) -> dict[str, tuple[SmootherConfig, bool]]:
    off = dict(ego_scale=(1e8, 1e8, 1e8), velocity_prior=False)
    # run_rollout applies SmootherConfig.with_full_odometry() to sequences with full readings:
    # the variants below state every field themselves, so that step is made a no-op
    shipped = base
    base = replace(base, odometry_network_ego=True, odometry_velocity_prior=True,
                   odometry_rel_mult=1.0, drift_mode=base.drift_mode)
    # the pedestrians' constant-velocity prior times m, from the one the wheel path uses
    # (odometry_accel_sigma where set, which with_full_odometry applies; else accel_sigma), set
    # for both paths; a gyroscope's readings are not full ones, so its path takes accel_sigma,
    # and m is then relative to the wheel's value too
    acc = shipped.odometry_accel_sigma or shipped.accel_sigma
    v = {f"default, accel x{m:g}{b}": (replace(shipped, accel_sigma=m * acc,
                                                odometry_accel_sigma=m * acc), True)
         for m in (0.1, 0.25, 0.5, 1.0, 2.0) for b in ("", ", batch")}
    v |= {
        "default": (shipped, True),
        "default, batch": (shipped, True),
        "default, no yaw drift": (replace(shipped, yaw_drift_sigma=None), True),
        **{f"default, odometry yaw {y:g}{b}": (replace(shipped, odometry_yaw_drift_sigma=y,
                                                        gyro_yaw_drift_sigma=y), True)
           for y in (0.001, 0.002, 0.0025, 0.003, 0.005, 0.006, 0.008) for b in ("", ", batch")},
        "default, no yaw drift, batch": (replace(shipped, yaw_drift_sigma=None), True),
        "default, feedback refined": (replace(shipped, feedback="refined"), True),
        "default, feedback network": (replace(shipped, feedback="network"), True),
        "default, feedback refined, batch": (replace(shipped, feedback="refined"), True),
        "default, bias 0.003, batch": (replace(shipped, odometry_bias_sigma=0.003), True),
        "default, bias 0.01, batch": (replace(shipped, odometry_bias_sigma=0.01), True),
        "default, ramp 0.01, batch": (replace(shipped, odometry_drift_sigma=0.01), True),
        "hybrid, no odometry, batch": (base, False),
        "default, ramp 0.01": (replace(shipped, odometry_drift_sigma=0.01), True),
        "default, ramp 0.02": (replace(shipped, odometry_drift_sigma=0.02), True),
        "default, ramp 0.03": (replace(shipped, odometry_drift_sigma=0.03), True),
        "hybrid, no odometry": (base, False),
        "+ odometry, no ego / vel": (replace(base, **off), True),
        "+ odometry, no ego / vel, rel x4": (replace(base, rel_scale=4 * base.rel_scale, **off),
                                             True),
        "+ odometry, no ego / vel, ramp 0.03": (replace(base, odometry_drift_sigma=0.03, **off),
                                                True),
        "+ odometry, ramp 0.03": (replace(base, odometry_drift_sigma=0.03), True),
        "+ odometry, no ego / vel, rel x10": (replace(base, rel_scale=10 * base.rel_scale,
                                                      **off), True),
        "+ odometry, no ego / vel, rel x30": (replace(base, rel_scale=30 * base.rel_scale,
                                                      **off), True),
        "+ odometry, no ego / vel / rel": (replace(base, rel_scale=1e8, **off), True),
        "+ odometry, no ego / vel / rel, relin all": (replace(
            base, rel_scale=1e8, relin_frames=None, max_iters=5, **off), True),
        "default, no camera prior": (replace(shipped, cam_accel_sigma=None), True),
        "default, no camera prior, batch": (replace(shipped, cam_accel_sigma=None), True),
        "default, camera prior x3": (replace(shipped, cam_accel_sigma=None if base.cam_accel_sigma
                                             is None else tuple(3 * np.asarray(
                                                 base.cam_accel_sigma))), True),
        "default, rel corr 0.43": (replace(shipped, rel_corr=0.43), True),
        "default, rel corr 0.43, batch": (replace(shipped, rel_corr=0.43), True),
        "default, rel corr 1": (replace(shipped, rel_corr=1.0), True),
        "default, relin all": (replace(shipped, relin_frames=None, max_iters=5), True),
        "+ odometry, no ego / vel, rel x100": (replace(base, rel_scale=100 * base.rel_scale,
                                                       **off), True),
        "+ odometry, no ego / vel, rel x40": (replace(base, rel_scale=40 * base.rel_scale,
                                                      **off), True),
        "+ odometry, drift graph, rel x4": (replace(base, drift_mode="graph", drift_sigma=0.1,
                                                    drift_walk=0.02, rel_scale=4 * base.rel_scale),
                                            True),
        "+ odometry, no ego / vel, rel x10, bias 0.01": (replace(
            base, rel_scale=10 * base.rel_scale, odometry_bias_sigma=0.01, **off), True),
        "+ odometry, no ego / vel, rel x4, bias 0.01": (replace(
            base, rel_scale=4 * base.rel_scale, odometry_bias_sigma=0.01, **off), True),
        "+ odometry, drift graph, rel x4, bias 0.01": (replace(
            base, drift_mode="graph", drift_sigma=0.1, drift_walk=0.02,
            rel_scale=4 * base.rel_scale, odometry_bias_sigma=0.01), True),
        "+ odometry, no ego / vel, rel x10, accel x2": (replace(
            base, rel_scale=10 * base.rel_scale, accel_sigma=2 * base.accel_sigma, **off), True),
        "hybrid + odometry": (base, True),
        "+ odometry, drift graph 0.1/0.02": (replace(base, drift_mode="graph", drift_sigma=0.1,
                                                     drift_walk=0.02), True),
        "+ odometry, drift graph 0.2/0.05": (replace(base, drift_mode="graph", drift_sigma=0.2,
                                                     drift_walk=0.05), True),
        "+ odometry, no vel prior": (replace(base, velocity_prior=False), True),
        "+ odometry, ego x10": (replace(base, ego_scale=tuple(
            10 * np.broadcast_to(np.asarray(base.ego_scale, float), (3,)))), True),
    }
    # the batch's speed prior (batch.BATCH_SPEED_PRIOR) with a tighter standing mode: a
    # standing pedestrian held still is a landmark the wheel's yaw bias cannot move
    # (scripts/odometry_bound.py)
    for sd in (0.005, 0.01, 0.02):
        sp = (BATCH_SPEED_PRIOR[0], sd, *BATCH_SPEED_PRIOR[2:])
        v[f"default, stand {sd:g}, batch"] = (replace(shipped, speed_prior=sp,
                                                      speed_on=BATCH_SPEED_ON), True)
    # the batch's stationary pass (hybrid_vb/stationary.py): "still W/SPEED/SIGMA"
    for st in ((4, 0.02, 0.02), (4, 0.04, 0.03), (8, 0.02, 0.01), (4, 0.02, 0.05)):
        tag = "/".join(f"{x:g}" for x in st)
        v[f"default, still {tag}, batch"] = (replace(shipped, odometry_batch_stationary=st),
                                             True)
        v[f"hybrid, no odometry, still {tag}, batch"] = (replace(base, batch_stationary=st),
                                                         False)
    v["default, no still, batch"] = (replace(shipped, odometry_batch_stationary=None), True)
    # the batch's constant-velocity factors under Huber's kernel (hybrid_vb/robust_cv.py):
    # "huber SIGMA/K/PASSES"; the default with a wheel since session 20 is 0.05/1.5/2, and
    # "default, no huber, batch" is the batch before it
    v["default, no huber, batch"] = (replace(shipped, odometry_batch_accel_huber=None), True)
    # ... without the batch's speed prior (with a wheel the odometry holds the speed), and
    # without both
    v["default, no speed, batch"] = (shipped, True)
    v["default, no speed, no huber, batch"] = (replace(shipped, odometry_batch_accel_huber=None),
                                               True)
    for hb in ((0.05, 1.5, 2), (0.1, 1.0, 2), (0.03, 2.0, 2), (0.05, 1.5, 1), (0.02, 1.5, 3),
               (0.025, 1.5, 2)):
        tag = "/".join(f"{x:g}" for x in hb)
        v[f"default, huber {tag}, batch"] = (replace(shipped, batch_accel_huber=hb,
                                                     odometry_batch_accel_huber=hb), True)
        v[f"hybrid, no odometry, huber {tag}, batch"] = (replace(base, batch_accel_huber=hb),
                                                         False)
    # ... with its base std from each sequence's own residuals, between FLOOR and the sigma
    # (SmootherConfig.batch_accel_huber_floor): "huber adapt FLOOR"
    for fl in (0.005, 0.01, 0.02):
        v[f"default, huber adapt {fl:g}, batch"] = (replace(shipped, batch_accel_huber_floor=fl),
                                                    True)
        v[f"hybrid, no odometry, huber 0.05/1.5/2 adapt {fl:g}, batch"] = (replace(
            base, batch_accel_huber=(0.05, 1.5, 2), batch_accel_huber_floor=fl), False)
    # the odometry's drift ramps scaled by the sensor's stated sigma over the default wheel's
    # (smooth --odometry-ramps scaled, SmootherConfig.odometry_ramp_ratio)
    for b in ("", ", batch"):
        v[f"default, ramp scaled{b}"] = (shipped.with_odometry_ramps("scaled"), True)
    # the batch's covariances from its graph with a walking drift (batch.walk_graph)
    walk = dict(batch_drift="walk", batch_drift_sigma=0.1, batch_drift_walk=0.05,
                batch_drift_speed_scale=1000.0)
    v["default, walk, batch"] = (replace(shipped, **walk), True)
    v["hybrid, no odometry, walk, batch"] = (replace(base, **walk), False)
    for k in ("default", "hybrid, no odometry"):  # the network given the camera's motion
        for g in ("odometry", "truth", "truth step", "truth tracks"):
            for b in ("", ", batch"):
                v[f"{k}, state {g}{b}"] = v[k]
    return {k: x for k, x in v.items() if names is None or k in names}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--kind", default="wheel", choices=("wheel", "gyro"))
    p.add_argument("--cameras", type=int, default=8)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--odometry-seed", type=int, default=11)
    p.add_argument("--odometry-params", default=None, metavar="NAME=VALUE,...",
                   help="another sensor's simulator parameters (data build --odometry-params)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--part", default="val")
    p.add_argument("--scenes", nargs="+", default=None)
    p.add_argument("--variants", nargs="+", default=None)
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    p.add_argument("--other", default=None, metavar="CKPT",
                   help="a second model: each variant also runs with it and its own "
                        "calibration, as 'other: VARIANT', on the same sequences and readings")
    a = p.parse_args()
    torch.set_num_threads(1)
    model, tcfg, calib, _ = load_checkpoint(a.checkpoint)
    kw = {} if a.scenes is None else {"scenes": a.scenes}
    seqs, cam_of, cams = val_sequences(a.cameras, a.seed, a.part, **kw)
    ocfg = parse_params(a.odometry_params, a.kind)
    seqs = [with_odometry(s, ocfg, a.odometry_seed) for s in seqs]
    base = SmootherConfig.from_dict(calib["smoother"])
    G.update(models={"": (model, tcfg.smooth_states)}, seqs=seqs)
    raw = rollout_sequences(model, seqs, tcfg.smooth_states)
    res = {"network alone": [error_terms(s, r["camera"], r["positions"], "rollout")
                             for s, r in zip(seqs, raw)]}
    if a.kind == "wheel":
        res["odometry alone"] = []
        for s, r in zip(seqs, raw):
            cam = dead_reckoning(s.odometry)
            res["odometry alone"].append(error_terms(
                s, cam, place_on(r["camera"], r["positions"], cam), "rollout"))
    vs = variants(base, a.variants)
    if a.other:
        m2, t2, c2, _ = load_checkpoint(a.other)
        G["models"]["other"] = (m2, t2.smooth_states)
        vs.update({f"other: {k}": x for k, x in variants(
            SmootherConfig.from_dict(c2["smoother"]), a.variants).items()})
    tasks = [(k, c.to_dict(), i, u) for k, (c, u) in vs.items() for i in range(len(seqs))]
    res.update(run_pool(_one, tasks, vs, len(seqs), a.jobs))
    print(f"{len(seqs)} sequences, {a.kind} odometry (seed {a.odometry_seed}, {ocfg}); "
          "| estimate | dx | dt | in95 | per camera dx/dt |")
    print_per_camera(res, cam_of, len(cams))
    print("\ncamera position / yaw in95 (pooled):")
    for name in vs:
        m = summarize(res[name])
        print(f"| {name} | {m['camera_in95']:.3f} | {m['yaw_in95']:.3f} |")
    ref = "odometry alone" if a.kind == "wheel" else "network alone"
    first = next(iter(vs))
    print(f"\nratios (95 % paired bootstrap over sequences) to {ref} and to '{first}':")
    for name in vs:
        cells = [f"{key} {r:.3f} [{lo:.3f}, {hi:.3f}]" for other in (ref, first)
                 for key in ("dx", "dt")
                 for r, lo, hi in [ratio_interval(res[name], res[other], key)]]
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
