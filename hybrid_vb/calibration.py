"""Calibrate the smoother's noise once, on validation data, and store it in the checkpoint.

- ``pixel_sigma``: robust spread of the box centres around the projections of the true
  half-height points (heights estimated from the boxes, as the smoother does), val part.
- ``accel_sigma``: robust spread of the true second differences of the training trajectories.
- ``ego_scale`` / ``rel_scale`` / ``vel_scale``: one scale per learned-prior factor kind, fitted
  on the network's predictions made inside the hybrid rollout over the val part, so that 95 %
  of their NEES fall under the chi-square 95 % quantile of their dimension. Two passes (the
  predictions depend on the refined state, which depends on the scales).
- ``drift_sigma``: the prior of the common-velocity drift (``factors/drift.py``), found by
  bisection so that the hybrid rollout's pedestrian positions on the val part have in95 = 0.93
  (the drift is what makes world-frame errors grow; nothing else sets its size). The target
  sits inside DESIGN.md's 0.90-0.98 band, towards its lower end, because a looser drift prior
  also loosens the estimate itself.
"""

from __future__ import annotations

import numpy as np

from . import geometry as geo
from .hybrid import TrackHeights, run_rollout
from .metrics import gt_in_first_camera
from .sequence import Sequence
from .smoother import SmootherConfig

CHI2_95 = {2: 5.991464547107979, 3: 7.814727903251178}
MIN_PIXEL_SIGMA = 0.2  # px; ideal boxes are exact, keep the system well conditioned


def robust_std(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan")
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def pixel_residuals(seqs: list[Sequence]) -> np.ndarray:
    """Box centre minus the projection of the true half-height point (online heights)."""
    out = []
    for seq in seqs:
        heights = TrackHeights(seq)
        for t in range(seq.T):
            for n in np.flatnonzero(seq.observed[t]):
                heights.observe(int(n), seq.boxes[t, n])
                p = geo.transform_to(seq.gt_camera[t], seq.gt_positions[t, n])
                uv = geo.project_point(p, heights.half(int(n)), seq.camera_height,
                                       seq.intrinsics)
                out.append(geo.box_centre(seq.boxes[t, n]) - uv)
    return np.array(out).reshape(-1, 2)


def accel_sigma(seqs: list[Sequence]) -> float:
    """Robust std (m per step^2) of the true second differences of every track."""
    d = []
    for seq in seqs:
        p = seq.gt_positions
        a = p[2:] - 2 * p[1:-1] + p[:-2]
        d.append(a[np.isfinite(a[..., 0])])
    return robust_std(np.concatenate(d)) if d else 0.1


def prediction_nees(model, seqs: list[Sequence], cfg: SmootherConfig,
                    smooth_states: bool = False) -> dict[str, np.ndarray]:
    """NEES of the network's ego-motion (3 dof), relative positions and velocities (2 dof)
    as predicted inside the hybrid rollout, against the true relative quantities."""
    nees = {"ego": [], "rel": [], "vel": []}
    for seq in seqs:
        recs = []
        run_rollout(model, seq, cfg, smooth_states,
                    on_prediction=lambda t, out, recs=recs: recs.append((t, out)))
        cam, pos = gt_in_first_camera(seq)
        for t, out in recs:
            e = geo.pose_between(cam[t - 1], cam[t]) - out.ego
            e[2] = geo.wrap_angle(e[2])
            nees["ego"].append(_nees1(e, out.ego_cov))
            act = out.active & np.isfinite(pos[t, :, 0])
            rel = geo.transform_to(cam[t - 1], pos[t])
            for n in np.flatnonzero(act):
                nees["rel"].append(_nees1(rel[n] - out.pos[n], out.pos_cov[n]))
            vok = act & np.isfinite(pos[t - 1, :, 0])
            v = geo.transform_to(np.r_[0.0, 0.0, cam[t - 1, 2]], pos[t] - pos[t - 1])
            for n in np.flatnonzero(vok):
                nees["vel"].append(_nees1(v[n] - out.vel[n], out.vel_cov[n]))
    return {k: np.array(v) for k, v in nees.items()}


def _nees1(e, C) -> float:
    return float(e @ np.linalg.solve(C, e))


def calibrate(model, val_seqs: list[Sequence], train_seqs: list[Sequence],
              base: SmootherConfig | None = None, smooth_states: bool = False,
              passes: int = 2, log=print) -> tuple[SmootherConfig, dict]:
    """Fit the smoother's noise on validation data. Returns the config and a report."""
    cfg = SmootherConfig(**(base.to_dict() if base else {}))
    r = pixel_residuals(val_seqs)
    cfg.pixel_sigma = max(MIN_PIXEL_SIGMA, robust_std(r))
    cfg.accel_sigma = accel_sigma(train_seqs)
    report = {"pixel_sigma": cfg.pixel_sigma, "accel_sigma": cfg.accel_sigma, "passes": []}
    if cfg.drift_sigma is None:
        cfg.drift_sigma = 0.05
    for _ in range(passes):
        nees = prediction_nees(model, val_seqs, cfg, smooth_states)
        q = {k: float(np.quantile(v, 0.95)) if v.size else float("nan")
             for k, v in nees.items()}
        dims = {"ego": 3, "rel": 2, "vel": 2}
        for k, attr in (("ego", "ego_scale"), ("rel", "rel_scale"), ("vel", "vel_scale")):
            if np.isfinite(q[k]):
                # the NEES were measured with the network's covariances (scale 1)
                setattr(cfg, attr, max(q[k] / CHI2_95[dims[k]], 1e-3))
        report["passes"].append({k: getattr(cfg, a) for k, a in
                                 (("ego", "ego_scale"), ("rel", "rel_scale"),
                                  ("vel", "vel_scale"))})
        log(f"calibration pass: pixel {cfg.pixel_sigma:.3f} px, accel {cfg.accel_sigma:.3f} m, "
            f"scales ego {cfg.ego_scale:.3f} rel {cfg.rel_scale:.3f} vel {cfg.vel_scale:.3f}")
    cfg.drift_sigma, report["drift"] = fit_drift(model, val_seqs, cfg, smooth_states, log=log)
    return cfg, report


def val_in95(model, seqs: list[Sequence], cfg: SmootherConfig, smooth_states: bool) -> dict:
    from .metrics import error_terms, summarize

    terms = []
    for seq in seqs:
        r = run_rollout(model, seq, cfg, smooth_states)
        terms.append(error_terms(seq, r.camera, r.positions, "rollout", r.positions_cov))
    return summarize(terms)


def fit_drift(model, seqs, cfg: SmootherConfig, smooth_states: bool, target: float = 0.93,
              iters: int = 5, bounds=(0.005, 0.3), log=print):
    """Bisection (in log space) of ``drift_sigma`` for val in95 = ``target``."""
    lo, hi = np.log(bounds[0]), np.log(bounds[1])
    trace = []
    best = None
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        trial = SmootherConfig(**{**cfg.to_dict(), "drift_sigma": float(np.exp(mid))})
        m = val_in95(model, seqs, trial, smooth_states)
        trace.append({"drift_sigma": trial.drift_sigma, "in95": m["in95"], "dx": m["dx"],
                      "dt": m["dt"]})
        log(f"drift {trial.drift_sigma:.4f} m/step: val in95 {m['in95']:.3f}, dx {m['dx']:.3f}")
        if best is None or abs(m["in95"] - target) < abs(best[1] - target):
            best = (trial.drift_sigma, m["in95"])
        if m["in95"] < target:
            lo = mid
        else:
            hi = mid
    return best[0], trace


def calibrate_checkpoint(path, max_sequences: int | None = None, log=print) -> dict:
    """Calibrate a ViewBirdiformer checkpoint on its own val part and store the result in it."""
    from .model.checkpoint import load_checkpoint, save_checkpoint
    from .train import split_sequences

    model, tcfg, calib, meta = load_checkpoint(path)
    if not getattr(model, "predicts_camera", True):
        raise ValueError("only ViewBirdiformer checkpoints drive the smoother")
    val = split_sequences(tcfg.scene, tcfg.split, "val", tcfg.condition)
    train = split_sequences(tcfg.scene, tcfg.split, "train", tcfg.condition)
    if max_sequences:
        val = val[::max(1, len(val) // max_sequences)][:max_sequences]
    cfg, report = calibrate(model, val, train, smooth_states=tcfg.smooth_states, log=log)
    calib = {"smoother": cfg.to_dict(), "report": report,
             "fitted_on": f"{tcfg.scene}/{tcfg.split}/val/{tcfg.condition}",
             "val_sequences": len(val)}
    save_checkpoint(path, model, tcfg, calibration=calib, meta=meta)
    return calib


def main(argv=None) -> int:
    import argparse
    import sys
    from pathlib import Path

    from .errors import HybridVBError

    p = argparse.ArgumentParser(prog="python -m hybrid_vb.calibration",
                                description="Fit the smoother's noise on a checkpoint's val part "
                                "(pixel and acceleration noise, learned-prior scales) and store "
                                "it in the checkpoint.")
    p.add_argument("checkpoints", nargs="+", type=Path)
    p.add_argument("--max-sequences", type=int, default=40,
                   help="val sequences used (evenly spaced), to bound the time")
    a = p.parse_args(argv)
    try:
        for ck in a.checkpoints:
            calibrate_checkpoint(ck, a.max_sequences, log=lambda m, ck=ck: print(f"{ck}: {m}"))
    except (HybridVBError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
