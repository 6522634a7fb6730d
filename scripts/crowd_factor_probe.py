"""Val-only probe: does the crowd (reprojection + constant-velocity factors), without the
network's factors, improve a camera held by wheel odometry? (docs/RESULTS.md, "The smoother's
settings on many random cameras", "A restart that threw the odometry away")

One training scene's val part rendered with one of the 8 cameras of ``random_cameras(8, 7)``
(the val_odometry draw), ``ideal`` or ``noisy`` boxes, wheel odometry simulated with seed 11.
Rows: dead reckoning; the shipped hybrid with odometry; the graph without any network factor
(reprojection, pedestrian constant velocity, camera prior, odometry) with the pedestrians'
constant-velocity prior as calibrated, tighter, looser, off; the same as one batch solve. The
last column counts the frames where the smoother failed (without the network's relative
positions a track node can be unconstrained) and the batch solves that failed (the online
estimate is then reported).

    python scripts/crowd_factor_probe.py --condition ideal --scene hotel --camera 3 --sequences 12
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
import torch

from hybrid_vb.data.odometry import OdometryConfig, with_odometry
from hybrid_vb.data.render import RenderConfig, random_cameras, render_scene
from hybrid_vb.hybrid import run_rollout
from hybrid_vb.metrics import error_terms, summarize
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.model.rollout import rollout_sequences
from hybrid_vb.odometry import dead_reckoning, place_on
from hybrid_vb.smoother import SmootherConfig


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--condition", default="ideal", choices=("ideal", "noisy"))
    p.add_argument("--scene", default="hotel", choices=("hotel", "eth", "students"))
    p.add_argument("--camera", type=int, default=3, help="index into random_cameras(8, 7)")
    p.add_argument("--sequences", type=int, default=12, help="the first N val sequences")
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    a = p.parse_args()
    torch.set_num_threads(1)
    cam = random_cameras(8, 7)[a.camera]
    rc = RenderConfig(camera=cam, condition=a.condition)
    seqs = list(render_scene(a.scene, "intra", "val", rc, seed=7))[:a.sequences]
    seqs = [with_odometry(s, OdometryConfig(kind="wheel"), 11) for s in seqs]
    model, tc, calib, _ = load_checkpoint(a.checkpoint)
    base = SmootherConfig.from_dict(calib["smoother"])
    # no network factor: its ego-motion and velocity priors off, its relative positions with no
    # weight (they still initialise the nodes); the odometry rule of with_full_odometry made a
    # no-op so that these fields hold as stated
    nonet = replace(base, ego_scale=(1e8,) * 3, velocity_prior=False, rel_scale=1e8,
                    odometry_network_ego=True, odometry_velocity_prior=True,
                    odometry_rel_mult=1.0)
    variants = {
        "hybrid with odometry (default)": (base, False),
        "no network factor": (nonet, False),
        "no network factor, pedestrian CV x0.25": (replace(nonet, accel_sigma=0.05), False),
        "no network factor, pedestrian CV x5": (replace(nonet, accel_sigma=1.0), False),
        "no network factor, no pedestrian CV": (replace(nonet, accel_sigma=1e3), False),
        "no network factor, no camera prior": (replace(nonet, cam_accel_sigma=None), False),
        "no network factor, batch": (nonet, True),
        "no network factor, no pedestrian CV, batch": (replace(nonet, accel_sigma=1e3), True),
    }
    raw = rollout_sequences(model, seqs, tc.smooth_states)
    rows = {"odometry alone": [
        error_terms(s, dead_reckoning(s.odometry),
                    place_on(r["camera"], r["positions"], dead_reckoning(s.odometry)), "rollout")
        for s, r in zip(seqs, raw)]}
    failed = {k: "" for k in rows}
    for name, (cfg, batch) in variants.items():
        rows[name] = []
        n_fail = n_batch = 0
        for s in seqs:
            r = run_rollout(model, s, cfg, tc.smooth_states, batch=batch)
            cam_est, pos = ((r.smoothed_camera, r.smoothed_positions) if batch
                            else (r.camera, r.positions))
            rows[name].append(error_terms(s, cam_est, pos, "rollout"))
            n_fail += int(np.sum(r.refine_failed))
            n_batch += int(batch and r.batch_failed is not None)
        failed[name] = f"{n_fail}" + (f" ({n_batch} batch solves failed)" if batch else "")
    print(f"{a.scene} val, first {len(seqs)} sequences, {a.condition} boxes, camera "
          f"{cam.image_width}x{cam.image_height} {cam.hfov_deg:.0f} deg {cam.camera_height:.2f} m,"
          " wheel odometry (seed 11)")
    print("| estimate | dx [m] | dt [m] | frames where the smoother failed |\n|---|---:|---:|---|")
    for name, terms in rows.items():
        m = summarize(terms)
        print(f"| {name} | {m['dx']:.3f} | {m['dt']:.3f} | {failed[name]} |")


if __name__ == "__main__":
    main()
