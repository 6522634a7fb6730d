"""Val-only: where dead reckoning's error comes from, and whether the network's rotation could
tell the odometry's yaw bias (issue "Odometry fusion": why the hybrid stays near dead
reckoning). Val parts of the three training scenes, each sequence rendered with one of K random
cameras (scripts/absmotion_probe.py), wheel readings simulated with --odometry-seed.

1. Dead reckoning re-simulated with one error source removed at a time (the same random draws:
   only the removed part's std is set to 0), scored like ``odometry alone`` in
   scripts/val_odometry.py (the network's pedestrians seen from the dead-reckoned camera).
2. The network's per-step yaw error in rollout (rms, autocorrelation, the rms of its mean over a
   sequence: what a bias estimate from it would carry), and the same for the online refined
   estimate, by the number of people in view.
3. The best a bias estimate from the network's yaw could do: per sequence, the mean of reading
   minus network over the steps, each weighted by its variance (network by people in view, as
   measured in 2, plus the reading's), shrunk by the bias prior; the bias error left, and dead
   reckoning with that estimate removed.

    python scripts/odometry_error_parts.py --cameras 8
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

from hybrid_vb import geometry as geo  # noqa: E402
from hybrid_vb.data.odometry import OdometryConfig, with_odometry  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.metrics import error_terms, summarize  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.model.rollout import rollout_sequences  # noqa: E402
from hybrid_vb.odometry import dead_reckoning, place_on  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402


def yaw_step_errors(seq, cam: np.ndarray) -> np.ndarray:
    """(T-1,) wrapped error of each estimated yaw increment."""
    g = geo.pose_between(seq.gt_camera[:-1], seq.gt_camera[1:])[:, 2]
    e = geo.pose_between(cam[:-1], cam[1:])[:, 2]
    return geo.wrap_angle(e - g)


BINS = ((0, 0), (1, 2), (3, 9), (10, 10 ** 6))  # people in view


def in_view(seq) -> np.ndarray:
    """(T-1,) the number of boxes seen at each frame t >= 1."""
    return np.isfinite(seq.boxes[1:, :, 0]).sum(1)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cameras", type=int, default=8)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--odometry-seed", type=int, default=11)
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    p.add_argument("--refined-every", type=int, default=3,
                   help="run the online smoother on every K-th sequence (part 2)")
    a = p.parse_args()
    torch.set_num_threads(1)
    model, tcfg, calib, _ = load_checkpoint(a.checkpoint)
    seqs, _, _ = val_sequences(a.cameras, a.seed)
    raw = rollout_sequences(model, seqs, tcfg.smooth_states)
    base = OdometryConfig(kind="wheel")
    parts = {
        "as simulated": base,
        "no yaw bias": replace(base, yaw_bias_std=0.0),
        "no scale error": replace(base, scale_std=0.0),
        "no yaw bias, no scale error": replace(base, yaw_bias_std=0.0, scale_std=0.0),
        "exact yaw (no bias, no yaw noise)": replace(base, yaw_bias_std=0.0, yaw_noise=0.0),
        "exact yaw, no scale error": replace(base, yaw_bias_std=0.0, yaw_noise=0.0,
                                             scale_std=0.0),
    }
    print(f"{len(seqs)} val sequences, {a.cameras} random cameras (seed {a.seed}), wheel "
          f"odometry seed {a.odometry_seed}; mean length {np.mean([s.T for s in seqs]):.1f} "
          "frames\n\n| dead reckoning | dx | dt |\n|---|---:|---:|")
    for name, cfg in parts.items():
        terms = []
        for s, r in zip(seqs, raw):
            so = with_odometry(s, cfg, a.odometry_seed)
            cam = dead_reckoning(so.odometry)
            terms.append(error_terms(so, cam, place_on(r["camera"], r["positions"], cam),
                                     "rollout"))
        m = summarize(terms)
        print(f"| {name} | {m['dx']:.3f} | {m['dt']:.3f} |")

    errs = [yaw_step_errors(s, r["camera"]) for s, r in zip(seqs, raw)]
    e = np.concatenate(errs)
    ac = [np.mean(np.concatenate([x[:-k] * x[k:] for x in errs if len(x) > k])) / np.mean(e ** 2)
          for k in (1, 2, 5)]
    means = np.array([x.mean() for x in errs])
    print(f"\nnetwork alone, per-step yaw error: rms {np.sqrt(np.mean(e ** 2)):.4f} rad, "
          f"autocorrelation lag 1 / 2 / 5 {ac[0]:.2f} / {ac[1]:.2f} / {ac[2]:.2f}; rms of its "
          f"mean over a sequence {np.sqrt(np.mean(means ** 2)):.4f} rad (the simulated yaw "
          f"bias: std {base.yaw_bias_std} rad per step)")

    cfg = SmootherConfig.from_dict(calib["smoother"])
    sel = range(0, len(seqs), a.refined_every)
    rows: dict[str, list] = {"network alone": [], "online refined (no odometry)": []}
    seen = []
    for i in sel:
        s, r = seqs[i], raw[i]
        run = run_rollout(model, s, cfg, tcfg.smooth_states)
        rows["network alone"].append(yaw_step_errors(s, r["camera"]))
        rows["online refined (no odometry)"].append(yaw_step_errors(s, run.camera))
        seen.append(in_view(s))
    nv = np.concatenate(seen)
    heads = []
    for lo, hi in BINS:
        span = f"{lo}" if lo == hi else f"{lo}+" if hi > 999 else f"{lo}-{hi}"
        heads.append(f"{span} ({((nv >= lo) & (nv <= hi)).sum()} steps)")
    print(f"\nper-step yaw error rms [rad] by people in view (every {a.refined_every}rd "
          "sequence)\n\n| estimate | " + " | ".join(heads) + " |\n|---|" + "---:|" * len(BINS))
    for name, v in rows.items():
        x = np.concatenate(v)
        cells = [f"{np.sqrt(np.mean(x[(nv >= lo) & (nv <= hi)] ** 2)):.4f}" for lo, hi in BINS]
        print(f"| {name} | " + " | ".join(cells) + " |")

    # 3. the bias from the network's yaw, every step weighted by its variance
    nv_all = np.concatenate([in_view(s) for s in seqs])
    sig_net = [np.sqrt(np.mean(e[(nv_all >= lo) & (nv_all <= hi)] ** 2)) for lo, hi in BINS]
    est_err, true_b, terms = [], [], []
    for s, r in zip(seqs, raw):
        so = with_odometry(s, base, a.odometry_seed)
        net_yaw = geo.pose_between(r["camera"][:-1], r["camera"][1:])[:, 2]
        n = in_view(s)
        var = np.select([(n >= lo) & (n <= hi) for lo, hi in BINS],
                        np.square(sig_net)) + base.yaw_noise ** 2
        d = geo.wrap_angle(so.odometry[:, 2] - net_yaw)
        b = (d / var).sum() / ((1 / var).sum() + 1 / base.yaw_bias_std ** 2)
        b_true = float(so.extras["odometry_drawn_yaw_bias"])
        est_err.append(b - b_true)
        true_b.append(b_true)
        odo = so.odometry.copy()
        odo[:, 2] -= b
        cam = dead_reckoning(odo)
        terms.append(error_terms(so, cam, place_on(r["camera"], r["positions"], cam), "rollout"))
    m = summarize(terms)
    print(f"\nyaw bias from the network's yaw: error rms {np.sqrt(np.mean(np.square(est_err))):.4f}"
          f" rad per step (the true biases' rms {np.sqrt(np.mean(np.square(true_b))):.4f}); "
          f"dead reckoning with it removed: dx {m['dx']:.3f}, dt {m['dt']:.3f}")


if __name__ == "__main__":
    main()
