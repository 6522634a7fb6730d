"""The batch's constant-velocity factors made robust: Huber's kernel by iterative reweighting.

People mostly walk straight and sometimes turn or stop: their second differences
``p(t + 1) - 2 p(t) + p(t - 1)`` are heavy-tailed (docs/RESULTS.md, "The wheel clause's
ceiling": rms 0.067, 1.4826 MAD 0.015 m per step^2 on val), which a Gaussian factor of one
width fits badly both ways. The batch's factors are linear (``factors.motion``), so the kernel is
applied by reweighting: at the current solution each factor's residual ``r`` (m per step^2, its
norm) gives Huber's weight ``w = min(1, k sigma / r)``, the factor is rebuilt with std
``sigma / sqrt(w)``, and the graph is solved again (``SmootherConfig.batch_accel_huber =
(sigma, k, passes)``). Repeated to convergence this is the Huber M-estimate.
"""

from __future__ import annotations

import numpy as np

from factors import make_constant_velocity_factor

__all__ = ["ROBUST_MOTION", "cv_residual_scale", "huber_sigma", "reweight_cv",
           "robust_motion_config"]

#: ``smooth --robust-motion on`` for a file without full odometry readings: (sigma, k, passes),
#: val's best (dx x0.89-0.93 on three draws of 16 cameras); on a fresh held-out draw dx x0.940
#: [0.914, 0.959], dt x0.968 pooled, but Zara 2's in95 0.992, so not the default
#: (docs/RESULTS.md, "Huber's kernel on the batch without odometry", session 21)
ROBUST_MOTION = (0.025, 1.5, 2)


def huber_sigma(r: float, sigma: float, k: float) -> float:
    """The std (m per step^2) of a factor of base std ``sigma`` whose residual norm is ``r``
    under Huber's kernel with threshold ``k`` sigmas: ``sigma`` inside, ``sqrt(sigma r / k)``
    beyond (``sigma / sqrt(w)`` with ``w = k sigma / r``)."""
    if not (np.isfinite(sigma) and sigma > 0 and np.isfinite(k) and k > 0):
        raise ValueError(f"batch_accel_huber needs a positive sigma and k, got {sigma!r}, {k!r}")
    r = float(r)
    return float(sigma) if r <= k * sigma else float(np.sqrt(sigma * r / k))


def robust_motion_config(cfg, choice: str):
    """``cfg`` (a SmootherConfig) under ``smooth --robust-motion choice``: "default" keeps the
    calibration's; "on" gives a file without full odometry readings :data:`ROBUST_MOTION`
    where its calibration has none (a wheel's own ``odometry_batch_accel_huber`` stays);
    "off" takes the pass away everywhere, with a wheel too. Only the batch runs the pass."""
    from dataclasses import replace

    from .errors import ConfigError
    from .smoother_config import ROBUST_MOTIONS

    if choice not in ROBUST_MOTIONS:
        raise ConfigError(f"--robust-motion must be one of {', '.join(ROBUST_MOTIONS)}, "
                          f"got {choice!r}")
    if choice == "on" and cfg.batch_accel_huber is None:
        return replace(cfg, batch_accel_huber=ROBUST_MOTION)
    if choice == "off":
        return replace(cfg, batch_accel_huber=None, odometry_batch_accel_huber=None)
    return cfg


def _cv_residuals(sm, values):
    """``(factor record, residual norm)`` of every constant-velocity factor of ``sm`` at
    ``values``: ``|p(t + 1) - 2 p(t) + p(t - 1)|``, m per step^2."""
    for f in sm.factors:
        if f.cv is not None:
            p0, p1, p2 = (np.asarray(values.atPoint2(key)) for key in f.cv)
            yield f, float(np.linalg.norm(p2 - 2 * p1 + p0))


def cv_residual_scale(sm, values) -> float:
    """The per-axis std (m per step^2) that the constant-velocity factors of ``sm`` show at
    ``values``: the median of their residual norms over the median of a Rayleigh norm of unit
    per-axis std, ``sqrt(2 ln 2)``, robust to the turns and stops; NaN without such factors."""
    r = [r for _, r in _cv_residuals(sm, values)]
    return float(np.median(r) / np.sqrt(2 * np.log(2))) if r else float("nan")


def reweight_cv(sm, values, sigma: float, k: float) -> int:
    """Rebuild every constant-velocity factor of ``sm`` (a window or batch smoother) with its
    Huber std at ``values`` (a gtsam.Values holding its points); returns how many were
    widened beyond ``sigma``."""
    wide = 0
    for f, r in _cv_residuals(sm, values):
        s = huber_sigma(r, sigma, k)
        wide += s > sigma
        f.factor = make_constant_velocity_factor(*f.cv, s)
    return int(wide)
