"""Odometry factors between consecutive camera poses (FORMAT.md ``odometry`` key).

A reading ``[dx, dy, dyaw]`` is the motion of camera t in the frame of camera t - 1 (metres,
radians; x forward, y left), with per-step standard deviations ``sigma`` as the user states
them: the noise of that plain vector, ``dx, dy`` in camera t - 1's axes. A full reading (wheel
odometry, visual-inertial odometry) is gtsam's own ``BetweenFactorPose2``, its noise on the
tangent at the reading (:func:`odometry_noise`): ``diag(sigma^2)`` rotated into it, which is
``Diagonal.Sigmas(sigma)`` where ``sigma_x == sigma_y``.
A rotation-only reading (a gyroscope: NaN in ``dx, dy``) constrains the yaw increment alone:
``e = wrap(theta1 - theta0 - dyaw)`` (1,), whose Jacobians in gtsam's body tangent
``[v_x, v_y, omega]`` are ``[0, 0, -1]`` and ``[0, 0, 1]``.

With a yaw-bias variable ``b`` (a 1-vector, rad per step: the reading's yaw is the truth plus
``b``, as a drifting gyroscope or wheel odometry reads), the ``*_biased`` factors use the
corrected reading: a full one ``e = Local(Pose2(dx, dy, dyaw - b), between(T0, T1))`` (3,),
a yaw-only one ``e = wrap(theta1 - theta0 - dyaw + b)`` (1,). The bias is observable from the
boxes (bearings show rotation), unlike a scale error (the common velocity).
"""

from __future__ import annotations

import functools
import math

import gtsam
import numpy as np

__all__ = ["biased_odometry_error_with_jacobians", "gyro_error", "make_biased_gyro_factor",
           "make_biased_odometry_factor", "make_gyro_factor", "make_odometry_factor",
           "odometry_noise"]


def _sigmas(sigma, n: int) -> np.ndarray:
    s = np.asarray(sigma, dtype=np.float64).reshape(-1)
    if s.shape != (n,) or not all(math.isfinite(x) and x > 0 for x in s):
        raise ValueError(f"sigma must be {n} positive finite numbers, got {sigma!r}")
    return s


def odometry_noise(reading: np.ndarray, sigma) -> gtsam.noiseModel.Base:
    """The noise model of a full reading ``[dx, dy, dyaw]`` (3,) whose stated ``sigma`` (3,)
    are the standard deviations of that plain vector (``dx, dy`` in camera t - 1's axes,
    FORMAT.md), on gtsam's ``Pose2`` tangent at the reading, where ``BetweenFactorPose2``'s
    error lives: ``M diag(sigma^2) M^T`` with ``M = blkdiag(R(dyaw)^T, 1)``, exact to first
    order (the conversion ``hybrid_vb.geometry.ego_cov_to_tangent`` makes of the network's
    ego-motion covariance; inlined here, the factors import nothing of ``hybrid_vb``). Where
    ``sigma_x == sigma_y`` the rotation leaves it as it is: ``Diagonal.Sigmas(sigma)``."""
    s = _sigmas(sigma, 3)
    if s[0] == s[1]:
        return gtsam.noiseModel.Diagonal.Sigmas(s)
    c, sn = math.cos(float(reading[2])), math.sin(float(reading[2]))
    M = np.array([[c, sn, 0.0], [-sn, c, 0.0], [0.0, 0.0, 1.0]])
    return gtsam.noiseModel.Gaussian.Covariance(M @ np.diag(s ** 2) @ M.T)


def make_odometry_factor(k0: int, k1: int, reading, sigma) -> gtsam.BetweenFactorPose2:
    """Full odometry reading ``[dx, dy, dyaw]`` (3,) between the ``Pose2`` keys ``k0`` (t - 1)
    and ``k1`` (t); ``sigma`` (3,) metres, metres, radians per step, the stds of the reading
    vector (:func:`odometry_noise`)."""
    r = np.asarray(reading, dtype=np.float64).reshape(-1)
    if r.shape != (3,) or not np.isfinite(r).all():
        raise ValueError(f"reading must be 3 finite numbers, got {reading!r}")
    return gtsam.BetweenFactorPose2(k0, k1, gtsam.Pose2(*r), odometry_noise(r, sigma))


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
    return gtsam.CustomFactor(gtsam.noiseModel.Diagonal.Sigmas(s), [k0, k1],
                              functools.partial(_gyro, float(dyaw)))


def biased_odometry_error_with_jacobians(reading: np.ndarray, T0: gtsam.Pose2, T1: gtsam.Pose2,
                                         b: float, jacobians: bool = True):
    """``e = Local(Pose2(dx, dy, dyaw - b), between(T0, T1))`` (3,) and, if asked,
    ``[d e/d T0 (3, 3), d e/d T1 (3, 3), d e/d b (3, 1)]``."""
    meas = gtsam.Pose2(float(reading[0]), float(reading[1]), float(reading[2]) - b)
    if not jacobians:
        return np.asarray(meas.localCoordinates(T0.between(T1))).reshape(3), None
    A0, A1 = np.zeros((3, 3), order="F"), np.zeros((3, 3), order="F")
    hx = T0.between(T1, A0, A1)
    H1, H2 = np.zeros((3, 3), order="F"), np.zeros((3, 3), order="F")
    e = np.asarray(meas.localCoordinates(hx, H1, H2)).reshape(3)
    # d meas / d b in meas's tangent: a pure rotation, [0, 0, -1]
    return e, [np.ascontiguousarray(H2 @ A0), np.ascontiguousarray(H2 @ A1),
               np.ascontiguousarray(-H1[:, 2:3])]


def _biased_full(reading: np.ndarray, this, values, H):
    k = this.keys()
    T0, T1 = values.atPose2(k[0]), values.atPose2(k[1])
    b = float(values.atVector(k[2])[0])
    if H is None:
        return biased_odometry_error_with_jacobians(reading, T0, T1, b, False)[0]
    e, J = biased_odometry_error_with_jacobians(reading, T0, T1, b, True)
    H[0], H[1], H[2] = J
    return e


def make_biased_odometry_factor(k0: int, k1: int, kb: int, reading, sigma) -> gtsam.CustomFactor:
    """Full reading ``[dx, dy, dyaw]`` between ``Pose2`` keys ``k0``, ``k1``, its yaw corrected
    by the 1-vector bias key ``kb``; ``sigma`` (3,) m, m, rad per step, the stds of the reading
    vector (:func:`odometry_noise`, at the uncorrected reading: the bias's own turn of the
    tangent, a few mrad, is left out of the noise)."""
    r = np.asarray(reading, dtype=np.float64).reshape(-1)
    if r.shape != (3,) or not np.isfinite(r).all():
        raise ValueError(f"reading must be 3 finite numbers, got {reading!r}")
    return gtsam.CustomFactor(odometry_noise(r, sigma), [k0, k1, kb],
                              functools.partial(_biased_full, r))


_JB = np.array([[1.0]])


def _biased_gyro(dyaw: float, this, values, H):
    k = this.keys()
    b = float(values.atVector(k[2])[0])
    e = gyro_error(values.atPose2(k[0]).theta(), values.atPose2(k[1]).theta(), dyaw - b)
    if H is not None:
        H[0], H[1], H[2] = _J0, _J1, _JB
    return np.array([e])


def make_biased_gyro_factor(k0: int, k1: int, kb: int, dyaw: float,
                            sigma: float) -> gtsam.CustomFactor:
    """Yaw-only reading ``dyaw`` (rad) from ``k0`` to ``k1``, corrected by the bias key
    ``kb``; ``sigma`` rad."""
    if not math.isfinite(float(dyaw)):
        raise ValueError(f"dyaw must be finite, got {dyaw!r}")
    return gtsam.CustomFactor(gtsam.noiseModel.Diagonal.Sigmas(_sigmas([sigma], 1)),
                              [k0, k1, kb], functools.partial(_biased_gyro, float(dyaw)))
