"""Val-only check of the drift ramps (issue "Absolute motion": covariances honest per sequence,
not only on average). The online hybrid of the shipped model, run once per sequence without a
ramp; each ramp is then added to its covariances (the ramp never moves the estimate), so every
ramp is scored on the same errors.

    python scripts/drift_check.py --cameras 16 --seed 8 --jobs 2

Ramps (each with the sigma of a checkpoint's calibration, or fitted here with ``--fit``):
``covariance`` = ``(t sigma)^2 I`` (frame index), ``network`` = ``(sigma S_t)^2 I`` with S_t the
network's planar ego-motion std summed over the steps (``hybrid_vb.records.drift_variance``).
Prints per ramp: in95 pooled, per scene, over the cameras (min / median / max), by people in
view, by frame, and the Gaussian negative log-likelihood of the errors (a proper score: lower is
better; it rewards covariances that are tight where the errors are small).

Val parts of the three training scenes, noisy, rollout, K random cameras (absmotion_probe's
draw: seed 7 and 8 are the val draws; the calibration's is 3000).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import val_sequences  # noqa: E402

from hybrid_vb.calibration.drift import group_residuals  # noqa: E402
from hybrid_vb.calibration.noise import CHI2_95  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402


def scores(E, C, F, sigma: float) -> tuple[np.ndarray, float]:
    """Per entry: inside the 95 % ellipse (bool); and the mean Gaussian NLL (nats, without
    the constant) of the errors under ``C + (F sigma)^2 I``."""
    S = C + ((F * sigma) ** 2)[:, None, None] * np.eye(2)
    q = np.einsum("ni,nij,nj->n", E, np.linalg.inv(S), E)
    return q <= CHI2_95[2], float(np.mean(0.5 * (q + np.log(np.linalg.det(S)))))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    p.add_argument("--other", nargs="*", default=[], metavar="CKPT",
                   help="also score these checkpoints' stored ramps (same network assumed)")
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--seed", type=int, default=8)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--fit", action="store_true",
                   help="also the ramp of each kind fitted here for pooled in95 0.95 (in-sample)")
    a = p.parse_args()
    model, tcfg, cal, _ = load_checkpoint(a.checkpoint)
    cfg = SmootherConfig.from_dict(cal["smoother"])
    seqs, cam_of, _ = val_sequences(a.cameras, a.seed)
    print(f"{len(seqs)} val sequences, {a.cameras} cameras (seed {a.seed}), noisy, rollout, "
          f"online hybrid of {a.checkpoint}", flush=True)
    groups = [(str(i), [s]) for i, s in enumerate(seqs)]
    res = {m: group_residuals(model, groups, cfg, tcfg.smooth_states, m, a.jobs)
           for m in ("covariance", "network")}
    ramps = []
    for path in [a.checkpoint, *a.other]:
        c = SmootherConfig.from_dict(load_checkpoint(path)[2]["smoother"])
        ramps.append((f"{Path(path).name}: {c.drift_mode} {c.drift_sigma:.4g}",
                      c.drift_mode, c.drift_sigma))
    if a.fit:
        from hybrid_vb.calibration.drift import drift_for_groups

        for m in ("covariance", "network"):
            sig = drift_for_groups(res[m], 0.95, rule="pooled",
                                   bounds=(1e-4, 1.0) if m == "covariance" else (1e-3, 100.0))
            ramps.append((f"fitted here: {m} {sig:.4g}", m, sig))
    seq_of = np.concatenate([np.full(len(r[0]), i) for i, r in enumerate(res["covariance"])])
    scene = np.array([s.scene for s in seqs])[seq_of]
    cams = cam_of[seq_of]
    frames = np.concatenate([r[2] for r in res["covariance"]]).astype(int)
    nvis = np.concatenate([np.isfinite(s.boxes[..., 0]).sum(1)[r[2].astype(int)]
                           for s, r in zip(seqs, res["covariance"])])
    print("\n| ramp | in95 | NLL | " + " | ".join(np.unique(scene)) + " | cameras min / median "
          "/ max | 0-3 / 4-9 / 10+ in view | frames 1-9 / 10-19 / 20+ |")
    print("|---|---|---|" + "---|" * len(np.unique(scene)) + "---|---|---|")
    for name, mode, sigma in ramps:
        E, C, F = (np.concatenate([r[i] for r in res[mode]]) for i in range(3))
        inside, nll = scores(E, C, F, sigma)
        per_scene = " | ".join(f"{inside[scene == s].mean():.3f}" for s in np.unique(scene))
        pc = [inside[cams == c].mean() for c in np.unique(cams)]
        vis = " / ".join(f"{inside[(nvis >= lo) & (nvis <= hi)].mean():.3f}"
                         for lo, hi in ((0, 3), (4, 9), (10, 10**6)))
        fr = " / ".join(f"{inside[(frames >= lo) & (frames <= hi)].mean():.3f}"
                        for lo, hi in ((1, 9), (10, 19), (20, 10**6)))
        print(f"| {name} | {inside.mean():.3f} | {nll:.3f} | {per_scene} | {min(pc):.2f} / "
              f"{np.median(pc):.2f} / {max(pc):.2f} | {vis} | {fr} |")


if __name__ == "__main__":
    main()
