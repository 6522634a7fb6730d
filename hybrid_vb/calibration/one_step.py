"""The one-step protocol's own calibration (ground-truth t - 1 state): scales from the one-step
predictions' NEES, the val grid on one-step accuracy, and the covariance scale that makes the
one-step in95 honest."""

from __future__ import annotations

import numpy as np

from ..metrics import gt_in_first_camera
from ..sequence import Sequence
from ..smoother import SmootherConfig
from .candidates import GRID_ACCEL, GRID_SCALE, _mul
from .noise import CHI2_95, one_step_prediction_nees, scales_from_nees


def calibrate_one_step(model, seqs: list[Sequence], cfg: SmootherConfig, accel_data: float,
                       smooth_states: bool = False, log=print) -> tuple[SmootherConfig, dict]:
    """The smoother's config for the one-step protocol: ``cfg``'s pixel noise, scales from
    the one-step predictions' NEES, then the same grid (scales x {0.35, 1}, acceleration noise
    ``accel_data`` (m, the trajectories' RMS) x {1, 4, 20}, the camera prior of ``cfg`` on or
    off) on val one-step refine-on
    ``dx + dt``, then the covariance scale (:func:`fit_cov_scale`); no drift (t-1 is ground
    truth)."""
    from ..hybrid import run_one_step
    from ..metrics import error_terms, summarize

    # no drift (t - 1 is ground truth) and no within-frame correlation: it was measured on
    # the rollout's predictions, whose errors share the network's own state errors
    base = SmootherConfig(**{**cfg.to_dict(), "drift_sigma": None, "rel_corr": 0.0,
                             "vel_corr": 0.0})
    scales_from_nees(base, one_step_prediction_nees(model, seqs, smooth_states))
    ego = "/".join(f"{x:.2f}" for x in np.broadcast_to(base.ego_scale, (3,)))
    log(f"one-step: NEES scales ego {ego} rel {base.rel_scale:.2f} vel {base.vel_scale:.2f}")
    report, best = {"grid": []}, None
    grid = [(m, a, c) for c in dict.fromkeys((None, base.cam_accel_sigma))
            for m in GRID_SCALE for a in GRID_ACCEL]
    for mult, am, cam in grid:
        trial = SmootherConfig(**{**base.to_dict(), "accel_sigma": accel_data * am,
                                  "cam_accel_sigma": cam,
                                  **{a: _mul(getattr(base, a), mult)
                                     for a in ("ego_scale", "rel_scale", "vel_scale")}})
        terms = []
        for seq in seqs:
            run = run_one_step(model, seq, trial, smooth_states)
            terms.append(error_terms(seq, run.camera, run.positions, "one-step",
                                     run.positions_cov))
        m = summarize(terms)
        report["grid"].append({"scale_mult": mult, "accel_mult": am,
                               "camera_prior": cam is not None, "dx": m["dx"],
                               "dt": m["dt"], "in95": m["in95"]})
        log(f"  one-step scales x{mult}, accel x{am}, camera prior "
            f"{'on' if cam else 'off'}: val dx {m['dx']:.3f} dt {m['dt']:.3f} "
            f"in95 {m['in95']:.3f}")
        if best is None or m["dx"] + m["dt"] < best[0]:
            best = (m["dx"] + m["dt"], trial)
    cfg1 = best[1]
    cfg1.cov_scale, report["cov_scale"] = fit_cov_scale(model, seqs, cfg1, smooth_states,
                                                        log=log)
    return cfg1, report


def fit_cov_scale(model, seqs: list[Sequence], cfg: SmootherConfig, smooth_states: bool,
                  target: float = 0.93, log=print) -> tuple[float, dict]:
    """The factor on the one-step refined covariances that gives val in95 = ``target``. The
    network reads the same boxes as the reprojection factors, so its errors and theirs are
    not independent and the fused covariance is too small; one scale, fitted like the
    rollout's drift, makes it honest (it leaves the estimate alone)."""
    from ..hybrid import run_one_step

    trial = SmootherConfig(**{**cfg.to_dict(), "cov_scale": 1.0})
    E, C = [], []
    for seq in seqs:
        run = run_one_step(model, seq, trial, smooth_states)
        _, pos = gt_in_first_camera(seq)
        ok = seq.observed & np.isfinite(run.positions[..., 0]) \
            & np.isfinite(run.positions_cov[..., 0, 0]) & np.isfinite(pos[..., 0])
        ok[0] = False  # frame 0: back-projection, not the smoother
        E.append((run.positions - pos)[ok])
        C.append(run.positions_cov[ok])
    E, C = np.concatenate(E), np.concatenate(C)
    nees = np.einsum("ni,nij,nj->n", E, np.linalg.inv(C), E)
    # in95(s) = share of nees / s <= chi2: s = the target quantile of nees over chi2
    scale = max(1.0, float(np.quantile(nees, target)) / CHI2_95[2])
    rep = {"in95_without": float(np.mean(nees <= CHI2_95[2])),
           "in95_with": float(np.mean(nees / scale <= CHI2_95[2])), "n": int(E.shape[0])}
    log(f"one-step covariance scale {scale:.2f}: val in95 {rep['in95_without']:.3f} -> "
        f"{rep['in95_with']:.3f} ({rep['n']} observed positions)")
    return scale, rep
