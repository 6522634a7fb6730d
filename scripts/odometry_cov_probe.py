"""Val-only: the batch's covariances with wheel odometry from the odometry covariance graph
(``SmootherConfig.odometry_cov="graph"``: the readings' scale error and yaw bias held as one
variable, no ramp) against the shipped ramps, on the same solves (the estimate is the same).
Val parts of the three training scenes, each sequence with one of K random cameras
(scripts/absmotion_probe.py), wheel odometry (seed 11 as scripts/val_odometry.py), noisy,
rollout.

    python scripts/odometry_cov_probe.py --cameras 8 --jobs 2
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import val_sequences  # noqa: E402

from hybrid_vb.data.odometry import parse_params, with_odometry  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.metrics import error_terms, summarize  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402

G: dict = {}


def _one(i):
    torch.set_num_threads(1)
    seq = G["seqs"][i]
    out = {}
    for mode, cfg in G["modes"].items():
        run = run_rollout(G["model"], seq, cfg, G["smooth"], batch=True)
        out[mode] = error_terms(seq, run.smoothed_camera, run.smoothed_positions, "rollout",
                                run.smoothed_positions_cov, run.smoothed_camera_cov)
        out[mode + "_yaw_std"] = float(np.sqrt(run.smoothed_camera_cov[-1, 2, 2]))
    return i, out


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cameras", type=int, default=8)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--odometry-seed", type=int, default=11)
    p.add_argument("--odometry-params", default=None, metavar="NAME=VALUE,...")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    p.add_argument("--priors", default="1", metavar="K,...",
                   help="the covariance graph's slow-error prior stds times each K (one graph "
                        "run per K; default 1: odometry_slow_prior as shipped)")
    p.add_argument("--no-ramp", action="store_true", help="leave out the ramps' run")
    a = p.parse_args()
    torch.set_num_threads(1)
    model, tcfg, calib, _ = load_checkpoint(a.checkpoint)
    seqs, _, _ = val_sequences(a.cameras, a.seed)
    ocfg = parse_params(a.odometry_params, "wheel")
    seqs = [with_odometry(s, ocfg, a.odometry_seed) for s in seqs]
    cfg = SmootherConfig.from_dict(calib["smoother"])
    modes = {} if a.no_ramp else {"ramp": cfg}
    for k in (float(x) for x in a.priors.split(",")):
        modes[f"graph, prior x{k:g}"] = replace(
            cfg, odometry_cov="graph",
            odometry_slow_prior=tuple(k * x for x in cfg.odometry_slow_prior))
    G.update(model=model, smooth=tcfg.smooth_states, seqs=seqs, modes=modes)
    import multiprocessing

    res = [None] * len(seqs)
    with multiprocessing.get_context("fork").Pool(a.jobs) as pool:
        for i, r in pool.imap_unordered(_one, range(len(seqs)), chunksize=2):
            res[i] = r
    print(f"{len(seqs)} sequences, {ocfg}")
    print("| covariances | dx | dt | in95 | camera in95 | yaw in95 | last yaw std (median) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for mode in G["modes"]:
        m = summarize([r[mode] for r in res])
        ys = np.median([r[mode + "_yaw_std"] for r in res])
        print(f"| {mode} | {m['dx']:.3f} | {m['dt']:.3f} | {m['in95']:.3f} | "
              f"{m['camera_in95']:.3f} | {m['yaw_in95']:.3f} | {ys:.4f} |")


if __name__ == "__main__":
    main()
