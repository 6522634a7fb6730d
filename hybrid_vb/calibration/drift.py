"""The drift fit: the hybrid rollout's position errors and covariances on each val camera,
in95 with the drift term added, and the bisection for the smallest ``drift_sigma`` that brings
every camera to the target."""

from __future__ import annotations

import numpy as np

from ..hybrid import run_rollout
from ..metrics import gt_in_first_camera
from ..sequence import Sequence
from ..smoother import SmootherConfig
from .candidates import Groups
from .noise import CHI2_95


def drift_residuals(model, seqs: list[Sequence], cfg: SmootherConfig,
                    smooth_states: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Errors (M, 2), smoother covariances without drift (M, 2, 2) and frame indices (M,) of
    every observed position of a hybrid rollout over ``seqs``."""
    base = SmootherConfig(**{**cfg.to_dict(), "drift_sigma": None})
    E, C, F = [], [], []
    for seq in seqs:
        r = run_rollout(model, seq, base, smooth_states)
        _, pos = gt_in_first_camera(seq)
        ok = seq.observed & np.isfinite(r.positions[..., 0]) & np.isfinite(pos[..., 0])
        E.append((r.positions - pos)[ok])
        C.append(r.positions_cov[ok])
        F.append(np.nonzero(ok)[0])
    return np.concatenate(E), np.concatenate(C), np.concatenate(F).astype(np.float64)


def in95_with_drift(E, C, F, sigma: float) -> float:
    """Share of NEES <= chi2_95(2) when each covariance grows by ``(t sigma)^2 I``."""
    cov = C + ((F * sigma) ** 2)[:, None, None] * np.eye(2)
    nees = np.einsum("ni,nij,nj->n", E, np.linalg.inv(cov), E)
    return float(np.mean(nees <= CHI2_95[2]))


def _bisect_drift(E, C, F, target: float, bounds) -> float | None:
    if in95_with_drift(E, C, F, 0.0) >= target:
        return None
    lo, hi = np.log(bounds[0]), np.log(bounds[1])
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if in95_with_drift(E, C, F, float(np.exp(mid))) < target:
            lo = mid
        else:
            hi = mid
    return float(np.exp(hi))


def drift_for_groups(residuals: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                     target: float = 0.93, bounds=(1e-4, 1.0)) -> float | None:
    """The smallest ``drift_sigma`` giving in95 >= ``target`` on every group of residuals
    ``(E, C, F)`` (:func:`drift_residuals`): the largest of the per-group bisections, or None
    where every group reaches the target without drift."""
    sig = [_bisect_drift(E, C, F, target, bounds) for E, C, F in residuals if E.shape[0]]
    sig = [x for x in sig if x is not None]
    return max(sig) if sig else None


def fit_drift(model, groups: Groups, cfg: SmootherConfig, smooth_states: bool,
              target: float = 0.93, bounds=(1e-4, 1.0), log=print):
    """``drift_sigma`` (m per step) for val in95 >= ``target`` on every val camera (the worst
    camera decides, as in :func:`choose_camera_and_feedback`). The drift leaves the estimate
    alone (``drift_mode="covariance"``), so one hybrid run per camera gives the residuals and
    the bisection runs on them alone."""
    res = [drift_residuals(model, seqs, cfg, smooth_states) for _, seqs in groups]
    sigma = drift_for_groups(res, target, bounds)
    rep = {"target": target, "per_camera": []}
    for (name, _), (E, C, F) in zip(groups, res):
        rep["per_camera"].append({"camera": name, "n": int(E.shape[0]),
                                  "in95_without": in95_with_drift(E, C, F, 0.0),
                                  "in95_with": in95_with_drift(E, C, F, sigma or 0.0)})
        log(f"  drift on {name}: val in95 {rep['per_camera'][-1]['in95_without']:.3f} -> "
            f"{rep['per_camera'][-1]['in95_with']:.3f} ({E.shape[0]} observed positions)")
    log(f"drift {sigma if sigma is None else round(sigma, 4)} m/step (worst camera in95 "
        f">= {target})")
    return sigma, rep
