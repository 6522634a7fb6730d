"""Val-only check of the drift ramp's clock with full (wheel) odometry (issue "Odometry
fusion": in95 in [0.90, 0.98] per scene). The online hybrid with the readings, run once per
sequence without a ramp; each clock's ramp ``(k F_t)^2 I`` is then added to the covariances
(the ramp never moves the estimate) with k fitted for pooled in95 0.95 on the fit draw, and
scored on an independent draw (other cameras, other odometry draws):

- ``t``: the frame index (the shipped ``drift_mode="covariance"``: k m per step);
- ``path``: the readings' path length up to t, ``L_t = sum_s |d_s|`` (a scale error);
- ``bias``: ``Q_t = sum_s s |d_s|`` (a constant yaw bias b turns step s by b s: the
  position error grows as b Q_t).

    python scripts/wheel_ramp_check.py --cameras 16 --jobs 2

Val parts of the three training scenes, noisy, rollout; fit: cameras seed 7, odometry seed 11
(the tuning seed); check: cameras seed 8, odometry seed 12.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import val_sequences  # noqa: E402

from hybrid_vb import parallel  # noqa: E402
from hybrid_vb.calibration.drift import drift_for_groups  # noqa: E402
from hybrid_vb.calibration.noise import CHI2_95  # noqa: E402
from hybrid_vb.data.odometry import OdometryConfig, with_odometry  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.metrics import gt_in_first_camera  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402

CLOCKS = ("t", "path", "bias")


def clocks(odometry: np.ndarray) -> dict[str, np.ndarray]:
    """Per frame (T,) of readings (T-1, 3): each clock's value (0 at frame 0)."""
    d = np.linalg.norm(odometry[:, :2], axis=1)
    s = np.arange(1, len(d) + 1)
    z = np.zeros(1)
    return {"t": np.r_[z, s].astype(float), "path": np.r_[z, np.cumsum(d)],
            "bias": np.r_[z, np.cumsum(s * d)]}


def _setup(model, cfgd, smooth):
    import torch

    torch.set_num_threads(1)
    return {"model": model, "cfg": SmootherConfig.from_dict(cfgd), "smooth": smooth}


def _task(state, seq):
    r = run_rollout(state["model"], seq, state["cfg"], state["smooth"])
    _, pos = gt_in_first_camera(seq)
    ok = seq.observed & np.isfinite(r.positions[..., 0]) & np.isfinite(pos[..., 0])
    f = np.nonzero(ok)[0]
    return ((r.positions - pos)[ok], r.positions_cov[ok],
            {k: v[f] for k, v in clocks(seq.odometry).items()}, f)


def residuals(model, cfg, smooth, cams: int, cam_seed: int, odo_seed: int, jobs: int):
    seqs, cam_of, _ = val_sequences(cams, cam_seed)
    seqs = [with_odometry(s, OdometryConfig("wheel"), odo_seed) for s in seqs]
    out = [None] * len(seqs)
    for i, v in parallel.run(_task, seqs, jobs, setup=_setup,
                             setup_args=(model, cfg.to_dict(), smooth), ordered=True):
        if isinstance(v, parallel.TaskFailure):
            raise SystemExit(f"sequence {i}: {v.message}")
        out[i] = v
    idx = np.concatenate([np.full(len(o[0]), i) for i, o in enumerate(out)])
    E = np.concatenate([o[0] for o in out])
    C = np.concatenate([o[1] for o in out])
    F = {k: np.concatenate([o[2][k] for o in out]) for k in CLOCKS}
    t = np.concatenate([o[3] for o in out])
    scene = np.array([s.scene for s in seqs])[idx]
    return E, C, F, t, scene, cam_of[idx]


def score(E, C, F, k):
    S = C + ((F * k) ** 2)[:, None, None] * np.eye(2)
    q = np.einsum("ni,nij,nj->n", E, np.linalg.inv(S), E)
    return q <= CHI2_95[2], 0.5 * (q + np.log(np.linalg.det(S)))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--jobs", type=int, default=2)
    a = p.parse_args()
    model, tcfg, cal, _ = load_checkpoint(a.checkpoint)
    base = SmootherConfig.from_dict(cal["smoother"])
    cfg = replace(base, odometry_drift_sigma=None)  # the graph's marginals only
    print(f"{a.checkpoint}: shipped odometry ramp {base.odometry_drift_sigma} m per step")
    fit = residuals(model, cfg, tcfg.smooth_states, a.cameras, 7, 11, a.jobs)
    chk = residuals(model, cfg, tcfg.smooth_states, a.cameras, 8, 12, a.jobs)
    ks = {c: drift_for_groups([(fit[0], fit[1], fit[2][c])], 0.95, (1e-6, 10.0), "pooled")
          for c in CLOCKS}
    ks["t (shipped)"] = base.odometry_drift_sigma
    cams = {"fit draw": val_sequences(a.cameras, 7)[2],
            "check draw": val_sequences(a.cameras, 8)[2]}
    for name, (E, C, F, t, scene, cam) in (("fit draw", fit), ("check draw", chk)):
        print(f"\n{name}: {len(E)} observed positions; in95 pooled / per scene / cameras "
              "min-median-max / by frame 0-9, 10-19, 20+; NLL (lower is better)")
        print("| clock | k | in95 | " + " | ".join(np.unique(scene)) +
              " | cameras | frames 0-9 / 10-19 / 20+ | NLL |")
        print("|---|---:|---:|" + "---:|" * len(np.unique(scene)) + "---|---|---:|")
        for c, k in ks.items():
            inside, nll = score(E, C, F[c.split(" ")[0]], k)
            sc = " | ".join(f"{inside[scene == s].mean():.3f}" for s in np.unique(scene))
            pc = np.array([inside[cam == j].mean() for j in np.unique(cam)])
            fr = " / ".join(f"{inside[m].mean():.3f}" for m in (t < 10, (t >= 10) & (t < 20),
                                                                  t >= 20))
            print(f"| {c} | {k:.4g} | {inside.mean():.3f} | {sc} | {pc.min():.2f}-"
                  f"{np.median(pc):.2f}-{pc.max():.2f} | {fr} | {nll.mean():.3f} |")
        inside, _ = score(E, C, F["t"], base.odometry_drift_sigma)
        q = np.einsum("ni,nij,nj->n", E, np.linalg.inv(C), E)
        print(f"\n{name}, per camera, the shipped ramp (in95 with it; without any ramp):")
        for j, cc in enumerate(cams[name]):
            m = cam == j
            bare = float(np.mean(q[m] <= CHI2_95[2]))
            rms = float(np.sqrt((E[m] ** 2).sum(1).mean()))
            print(f"  camera {j}: {cc.image_width}x{cc.image_height}, {cc.hfov_deg:.0f} deg, "
                  f"{cc.camera_height:.2f} m: in95 {inside[m].mean():.2f} ({bare:.2f}), "
                  f"rms error {rms:.3f} m")


if __name__ == "__main__":
    main()
