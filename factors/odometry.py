"""Odometry factors between consecutive camera poses (FORMAT.md ``odometry`` key).

A reading ``[dx, dy, dyaw]`` is the motion of camera t in the frame of camera t - 1 (metres,
radians; x forward, y left), with per-step standard deviations ``sigma`` as the user states
them. A full reading (wheel odometry, visual-inertial odometry) is gtsam's own
``BetweenFactorPose2`` with ``Diagonal.Sigmas(sigma)`` on the tangent of ``between(T0, T1)``.
A rotation-only reading (a gyroscope: NaN in ``dx, dy``) constrains the yaw increment alone:
``e = wrap(theta1 - theta0 - dyaw)`` (1,), whose Jacobians in gtsam's body tangent
``[v_x, v_y, omega]`` are ``[0, 0, -1]`` and ``[0, 0, 1]``.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

__all__ = ["gyro_error", "make_gyro_factor", "make_odometry_factor"]


def _sigmas(sigma, n: int) -> np.ndarray:
    s = np.asarray(sigma, dtype=np.float64).reshape(-1)
    if s.shape != (n,) or not all(math.isfinite(x) and x > 0 for x in s):
        raise ValueError(f"sigma must be {n} positive finite numbers, got {sigma!r}")
    return s


def make_odometry_factor(k0: int, k1: int, reading, sigma) -> gtsam.BetweenFactorPose2:
    """Full odometry reading ``[dx, dy, dyaw]`` (3,) between the ``Pose2`` keys ``k0`` (t - 1)
    and ``k1`` (t); ``sigma`` (3,) metres, metres, radians per step."""
    r = np.asarray(reading, dtype=np.float64).reshape(-1)
    if r.shape != (3,) or not np.isfinite(r).all():
        raise ValueError(f"reading must be 3 finite numbers, got {reading!r}")
    return gtsam.BetweenFactorPose2(k0, k1, gtsam.Pose2(*r),
                                    gtsam.noiseModel.Diagonal.Sigmas(_sigmas(sigma, 3)))


def gyro_error(theta0: float, theta1: float, dyaw: float) -> float:
    """``wrap(theta1 - theta0 - dyaw)`` (rad)."""
    return (theta1 - theta0 - dyaw + math.pi) % (2.0 * math.pi) - math.pi


_J0 = np.array([[0.0, 0.0, -1.0]])
_J1 = np.array([[0.0, 0.0, 1.0]])


def _gyro(dyaw: float, this, values, H):
    k = this.keys()
    e = gyro_error(values.atPose2(k[0]).theta(), values.atPose2(k[1]).theta(), dyaw)
    if H is not None:
        H[0], H[1] = _J0, _J1
    return np.array([e])


def make_gyro_factor(k0: int, k1: int, dyaw: float, sigma: float) -> gtsam.CustomFactor:
    """Rotation-only reading: the yaw increment ``dyaw`` (rad) from ``k0`` (t - 1) to ``k1``
    (t), standard deviation ``sigma`` (rad)."""
    if not math.isfinite(float(dyaw)):
        raise ValueError(f"dyaw must be finite, got {dyaw!r}")
    s = _sigmas([sigma], 1)
    import functools

    return gtsam.CustomFactor(gtsam.noiseModel.Diagonal.Sigmas(s), [k0, k1],
                              functools.partial(_gyro, float(dyaw)))
