"""Val-only: how wide the odometry's drift ramps should be for a sensor, from one run.

The ramps (SmootherConfig.odometry_drift_sigma, m per step, on every position; ...
odometry_yaw_drift_sigma / gyro_yaw_drift_sigma, rad per step, on the camera's yaw) only add
to the covariances, never move the estimate. So each sequence is solved once (the shipped
batch, or with --estimate online the online estimate; the ramps as configured, not scaled by
the sensor: ``odometry_ramp_ref=None``), the ramp it added is taken off and put back times F
(positions) or G (yaw) for every F, G of a grid, and the in95 of each is scored: which factor
a sensor needs, and what the rule of SmootherConfig.odometry_ramp_ratio (smooth
--odometry-ramps scaled) gives it. Val parts of the three training scenes, each sequence with
one of K random cameras (scripts/absmotion_probe.py), noisy, rollout. With a gyroscope only G
means anything (the positions keep the network's ramp).

    python scripts/ramp_probe.py --kind wheel --odometry-params yaw_noise=0.02 --jobs 2
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import TRAIN_SCENES, val_sequences  # noqa: E402
from ramp_heldout import rescaled_ramps  # noqa: E402

from hybrid_vb.data.odometry import parse_params, with_odometry  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.metrics import error_terms, summarize  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402

G: dict = {}
FACTORS = (0.25, 0.35, 0.5, 0.7, 0.85, 1.0, 1.2, 1.4, 1.7, 2.0, 2.5, 3.0)


def _one(i):
    torch.set_num_threads(1)
    seq = G["seqs"][i]
    if G["estimate"] == "online":
        run = run_rollout(G["model"], seq, G["cfg"], G["smooth"])
        return i, (run.camera, run.positions, run.positions_cov, run.camera_cov,
                   run.drift_var, run.yaw_drift_var)
    run = run_rollout(G["model"], seq, G["cfg"], G["smooth"], batch=True)
    return i, (run.smoothed_camera, run.smoothed_positions, run.smoothed_positions_cov,
               run.smoothed_camera_cov, run.smoothed_drift_var, run.smoothed_yaw_drift_var)


def _terms(seq, r, f: float, g: float):
    cam, pos, pcov, ccov, d, dy = r
    pcov, ccov = rescaled_ramps(pcov, ccov, d, dy, f, g)
    return error_terms(seq, cam, pos, "rollout", pcov, ccov)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--kind", default="wheel", choices=("wheel", "gyro"))
    p.add_argument("--cameras", type=int, default=8)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--odometry-seed", type=int, default=11)
    p.add_argument("--odometry-params", default=None, metavar="NAME=VALUE,...")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--estimate", default="batch", choices=("batch", "online"),
                   help="the batch (smooth's default) or the online estimate")
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    p.add_argument("--camera-factors", default=None, metavar="K,...",
                   help="also score the camera's position in95 with only its own ramp times "
                        "each K (the positions' and the yaw's as configured), pooled and per "
                        "scene")
    p.add_argument("--floors", default="0",
                   help="comma-separated floors phi of the position's ramp (a share of the "
                        "unscaled ramp that the sensor does not scale): F = sqrt(phi^2 + "
                        "(1 - phi^2) F_rule^2), each scored pooled and per scene")
    a = p.parse_args()
    floors = [float(x) for x in a.floors.split(",")]
    torch.set_num_threads(1)
    model, tcfg, calib, _ = load_checkpoint(a.checkpoint)
    seqs, scene_of = [], []
    for scene in TRAIN_SCENES:  # as val_sequences(a.cameras, a.seed): scene by scene
        part = val_sequences(a.cameras, a.seed, scenes=(scene,))[0]
        seqs += part
        scene_of += [scene] * len(part)
    ocfg = parse_params(a.odometry_params, a.kind)
    seqs = [with_odometry(s, ocfg, a.odometry_seed) for s in seqs]
    cfg = SmootherConfig.from_dict(calib["smoother"])
    rule = cfg.with_odometry_ramps("scaled").odometry_ramp_ratio(ocfg.stated_sigma())
    G.update(model=model, smooth=tcfg.smooth_states, seqs=seqs, estimate=a.estimate,
             cfg=replace(cfg, odometry_ramp_ref=None))
    import multiprocessing

    runs = [None] * len(seqs)
    with multiprocessing.get_context("fork").Pool(a.jobs) as pool:
        for i, r in pool.imap_unordered(_one, range(len(seqs)), chunksize=2):
            runs[i] = r
    print(f"{len(seqs)} sequences, the {a.estimate} estimate, {ocfg}; the rule's ratios "
          f"(translation, yaw) = {rule[0]:.3f}, {rule[1]:.3f}")
    print("| factor F = G | positions in95 (F) | camera in95 (F) | yaw in95 (G) |")
    print("|---:|---:|---:|---:|")
    for f in FACTORS:
        m = summarize([_terms(s, r, f, f) for s, r in zip(seqs, runs)])
        print(f"| {f:g} | {m['in95']:.3f} | {m['camera_in95']:.3f} | {m['yaw_in95']:.3f} |")
    rows = {"rule: F = r_xy, G = r_yaw": (rule[0], rule[1])}
    for w in (0.5, 0.8):
        f = float(np.sqrt(w * rule[0] ** 2 + (1 - w) * rule[1] ** 2))
        rows[f"F = sqrt({w:g} r_xy^2 + {1 - w:g} r_yaw^2), G = r_yaw"] = (f, rule[1])
    for name, (f, g) in rows.items():
        m = summarize([_terms(s, r, f, g) for s, r in zip(seqs, runs)])
        print(f"| {name} (F {f:.3f}, G {g:.3f}) | {m['in95']:.3f} | {m['camera_in95']:.3f} | "
              f"{m['yaw_in95']:.3f} |")
    names = list(dict.fromkeys(scene_of))
    if a.camera_factors is not None:
        print("\ncamera-only factor Fc on the camera's position ramp: camera in95, pooled and "
              "per scene")
        print("| Fc | pooled | " + " | ".join(names) + " |")
        print("|---:|---:|" + "---:|" * len(names))
        for fc in (float(x) for x in a.camera_factors.split(",")):
            terms = []
            for sq, r in zip(seqs, runs):
                cam, pos, pcov, ccov, d, dy = r
                ccov = rescaled_ramps(pcov, ccov, d, dy, fc, 1.0)[1]
                terms.append(error_terms(sq, cam, pos, "rollout", pcov, ccov))
            cells = []
            for sel in [None] + names:
                m = summarize([t for t, sc in zip(terms, scene_of) if sel is None or sc == sel])
                cells.append(f"{m['camera_in95']:.3f}")
            print(f"| {fc:g} | " + " | ".join(cells) + " |")
    print(f"\nthe rule with a floor phi (F = sqrt(phi^2 + (1 - phi^2) {rule[0]:.3f}^2), G = "
          f"{rule[1]:.3f}): positions / camera / yaw in95, pooled and per scene")
    print("| phi | F | pooled | " + " | ".join(names) + " |")
    print("|---:|---:|---|" + "---|" * len(names))
    for phi in floors:
        f = float(np.sqrt(phi ** 2 + (1 - phi ** 2) * rule[0] ** 2))
        terms = [_terms(s, r, f, rule[1]) for s, r in zip(seqs, runs)]
        cells = []
        for sel in [None] + names:
            m = summarize([t for t, sc in zip(terms, scene_of) if sel is None or sc == sel])
            cells.append(f"{m['in95']:.3f} / {m['camera_in95']:.3f} / {m['yaw_in95']:.3f}")
        print(f"| {phi:g} | {f:.3f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
