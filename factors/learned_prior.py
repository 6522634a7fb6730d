"""Network predictions as priors: ego-motion, relative pedestrian position and velocity.

Frames follow ``FORMAT.md``: a pose ``T = gtsam.Pose2(x, y, yaw)`` is camera-to-world; the
camera ground frame is x forward, y left; ``T.transformTo(p) = R(yaw)^T (p - t)``. Pose
Jacobians use gtsam's body-frame tangent ``[v_x, v_y, omega]``.
"""

from __future__ import annotations

import functools
import math

import gtsam
import numpy as np

__all__ = [
    "gaussian_noise",
    "make_ego_motion_factor",
    "make_relative_position_factor",
    "make_velocity_factor",
    "relative_position_error",
    "relative_position_error_with_jacobians",
    "velocity_error",
    "velocity_error_with_jacobians",
]


def gaussian_noise(cov) -> gtsam.noiseModel.Base:
    """Validated Gaussian noise model from a covariance.

    Parameters
    ----------
    cov : array_like, shape (d, d)
        Covariance in the factor's error units squared; must be finite, symmetric (to 1e-9
        relative) and positive definite.

    Returns
    -------
    gtsam.noiseModel.Base
        ``gtsam.noiseModel.Gaussian.Covariance(cov)`` (gtsam returns a Diagonal model for a
        diagonal ``cov``).

    Raises
    ------
    ValueError
        Naming the problem: not square, not finite, not symmetric, not positive definite.
    """
    C = np.array(cov, dtype=np.float64)
    if C.shape == (2, 2):  # the common case, checked in scalars (numpy's calls cost 5x)
        return _gaussian_noise_2x2(C)
    if C.ndim != 2 or C.shape[0] != C.shape[1] or C.shape[0] == 0:
        raise ValueError(f"covariance must be a non-empty square matrix, got shape {C.shape}")
    if not np.isfinite(C).all():
        raise ValueError(f"covariance has non-finite entries: {C.tolist()}")
    # cheap checks (this runs for every factor built): symmetry to 1e-9 relative, then Cholesky
    if np.abs(C - C.T).max() > 1e-9 * np.abs(C).max():
        raise ValueError(f"covariance is not symmetric: {C.tolist()}")
    C = 0.5 * (C + C.T)
    try:
        np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        raise ValueError(f"covariance is not positive definite: {C.tolist()}") from None
    return gtsam.noiseModel.Gaussian.Covariance(C)


def _gaussian_noise_2x2(C: np.ndarray) -> gtsam.noiseModel.Base:
    """:func:`gaussian_noise` of a 2 x 2 ``C``, the same checks and model: positive definite
    is ``a > 0`` and ``a d - b^2 > 0`` (where Cholesky succeeds)."""
    a, b, c, d = C.ravel().tolist()
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c) and math.isfinite(d)):
        raise ValueError(f"covariance has non-finite entries: {C.tolist()}")
    if abs(b - c) > 1e-9 * max(abs(a), abs(b), abs(c), abs(d)):
        raise ValueError(f"covariance is not symmetric: {C.tolist()}")
    b = 0.5 * (b + c)
    if not (a > 0.0 and a * d - b * b > 0.0):
        raise ValueError(f"covariance is not positive definite: {C.tolist()}")
    return gtsam.noiseModel.Gaussian.Covariance(np.array([[a, b], [b, d]]))


def _vec2(name: str, v) -> tuple[float, float]:
    if isinstance(v, np.ndarray) and v.shape == (2,):  # the common case, in scalars
        a, b = v.tolist()
        if isinstance(a, float) and math.isfinite(a) and math.isfinite(b):
            return a, b
    arr = np.asarray(v, dtype=np.float64).reshape(-1)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 2 finite numbers, got {v!r}")
    return float(arr[0]), float(arr[1])


def make_ego_motion_factor(key_prev: int, key_cur: int, delta_xyyaw, cov3x3):
    """Ego-motion prior as a C++ ``BetweenFactorPose2``.

    Parameters
    ----------
    key_prev, key_cur : int
        Keys of the camera poses at frames t-1 and t.
    delta_xyyaw : array_like, shape (3,)
        Predicted ``Pose2.between(T_prev, T_cur)`` = ``[dx, dy, dyaw]``, metres and radians, in
        the camera ground frame of t-1.
    cov3x3 : array_like, shape (3, 3)
        Covariance of the error ``Logmap(measured^-1 between(T_prev, T_cur))`` (body tangent
        ``[v_x, v_y, omega]`` of the measured relative pose).

    Returns
    -------
    gtsam.BetweenFactorPose2
    """
    d = np.asarray(delta_xyyaw, dtype=np.float64).reshape(-1)
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise ValueError(f"delta_xyyaw must be 3 finite numbers, got {delta_xyyaw!r}")
    return gtsam.BetweenFactorPose2(
        key_prev, key_cur, gtsam.Pose2(*d.tolist()), gaussian_noise(cov3x3)
    )


def relative_position_error_with_jacobians(
    p_rel: tuple[float, float], pose: gtsam.Pose2, point: np.ndarray, jacobians: bool = True
):
    """Relative-position error and, optionally, its Jacobians.

    Parameters
    ----------
    p_rel : tuple of 2 float
        Predicted position in the camera ground frame of ``pose``, metres.
    pose : gtsam.Pose2
        Camera-to-world pose.
    point : np.ndarray, shape (2,)
        World position, metres.
    jacobians : bool
        Whether to compute the Jacobians.

    Returns
    -------
    e : np.ndarray, shape (2,)
        ``T.transformTo(P) - p_rel``, metres, camera ground frame of ``pose``.
    J : list of np.ndarray or None
        ``[d e / d pose (2, 3), d e / d point (2, 2)]``, or None.
    """
    th = pose.theta()
    c = math.cos(th)
    s = math.sin(th)
    px, py = point.tolist()
    dx = px - pose.x()
    dy = py - pose.y()
    a = c * dx + s * dy
    b = c * dy - s * dx
    e = np.array([a - p_rel[0], b - p_rel[1]])
    if not jacobians:
        return e, None
    return e, [np.array([[-1.0, 0.0, b], [0.0, -1.0, -a]]), np.array([[c, s], [-s, c]])]


def relative_position_error(p_rel: tuple[float, float], this, values, H) -> np.ndarray:
    """CustomFactor callback on keys ``(pose: Pose2, point: Point2)``.

    Returns ``T.transformTo(P) - p_rel``, shape (2,), metres, camera ground frame of the pose;
    fills ``H[0]`` (2, 3) and ``H[1]`` (2, 2) when ``H`` is not None.
    """
    keys = this.keys()
    pose = values.atPose2(keys[0])
    point = values.atPoint2(keys[1])
    if H is None:
        return relative_position_error_with_jacobians(p_rel, pose, point, False)[0]
    e, J = relative_position_error_with_jacobians(p_rel, pose, point, True)
    H[0] = J[0]
    H[1] = J[1]
    return e


def make_relative_position_factor(
    pose_key: int, point_key: int, p_rel, cov2x2
) -> gtsam.CustomFactor:
    """Prior on a pedestrian position expressed in a camera's ground frame.

    Parameters
    ----------
    pose_key, point_key : int
        Keys of the camera ``Pose2`` and the pedestrian ``Point2`` (world frame).
    p_rel : array_like, shape (2,)
        Predicted ``T.transformTo(P)``, metres.
    cov2x2 : array_like, shape (2, 2)
        Covariance of ``p_rel``, metres^2, camera ground frame.

    Returns
    -------
    gtsam.CustomFactor
        2-dim factor with error :func:`relative_position_error`.
    """
    params = _vec2("p_rel", p_rel)
    return gtsam.CustomFactor(
        gaussian_noise(cov2x2),
        [pose_key, point_key],
        functools.partial(relative_position_error, params),
    )


def velocity_error_with_jacobians(
    v_rel: tuple[float, float],
    pose: gtsam.Pose2,
    point_prev: np.ndarray,
    point_cur: np.ndarray,
    jacobians: bool = True,
):
    """Velocity error and, optionally, its Jacobians.

    Parameters
    ----------
    v_rel : tuple of 2 float
        Predicted displacement per frame step in the camera ground frame of ``pose``, metres.
    pose : gtsam.Pose2
        Camera-to-world pose at the earlier frame.
    point_prev, point_cur : np.ndarray, shape (2,)
        World positions at the earlier and the later frame, metres.
    jacobians : bool
        Whether to compute the Jacobians.

    Returns
    -------
    e : np.ndarray, shape (2,)
        ``R(yaw)^T (P_cur - P_prev) - v_rel``, metres per frame step, camera ground frame.
    J : list of np.ndarray or None
        ``[d e / d pose (2, 3), d e / d P_prev (2, 2), d e / d P_cur (2, 2)]``, or None. The
        pose Jacobian is non-zero only in its rotation column.
    """
    th = pose.theta()
    c = math.cos(th)
    s = math.sin(th)
    x0, y0 = point_prev.tolist()
    x1, y1 = point_cur.tolist()
    dx = x1 - x0
    dy = y1 - y0
    a = c * dx + s * dy
    b = c * dy - s * dx
    e = np.array([a - v_rel[0], b - v_rel[1]])
    if not jacobians:
        return e, None
    return e, [
        np.array([[0.0, 0.0, b], [0.0, 0.0, -a]]),
        np.array([[-c, -s], [s, -c]]),
        np.array([[c, s], [-s, c]]),
    ]


def velocity_error(v_rel: tuple[float, float], this, values, H) -> np.ndarray:
    """CustomFactor callback on keys ``(pose: Pose2, point_prev: Point2, point_cur: Point2)``.

    Returns ``R(yaw)^T (P_cur - P_prev) - v_rel``, shape (2,), metres per frame step, camera
    ground frame of the pose; fills ``H[0]`` (2, 3), ``H[1]`` and ``H[2]`` (2, 2) when ``H``
    is not None.
    """
    keys = this.keys()
    pose = values.atPose2(keys[0])
    p0 = values.atPoint2(keys[1])
    p1 = values.atPoint2(keys[2])
    if H is None:
        return velocity_error_with_jacobians(v_rel, pose, p0, p1, False)[0]
    e, J = velocity_error_with_jacobians(v_rel, pose, p0, p1, True)
    H[0] = J[0]
    H[1] = J[1]
    H[2] = J[2]
    return e


def make_velocity_factor(
    pose_key: int, point_prev_key: int, point_cur_key: int, v_rel, cov2x2
) -> gtsam.CustomFactor:
    """Prior on a pedestrian's displacement, expressed in the earlier camera's ground frame.

    Parameters
    ----------
    pose_key : int
        Key of the camera ``Pose2`` at the earlier frame.
    point_prev_key, point_cur_key : int
        Keys of the pedestrian ``Point2`` at the earlier and the later frame (world frame).
    v_rel : array_like, shape (2,)
        Predicted ``R(yaw)^T (P_cur - P_prev)``, metres per frame step.
    cov2x2 : array_like, shape (2, 2)
        Covariance of ``v_rel``, (metres per frame step)^2.

    Returns
    -------
    gtsam.CustomFactor
        2-dim factor with error :func:`velocity_error`.
    """
    params = _vec2("v_rel", v_rel)
    return gtsam.CustomFactor(
        gaussian_noise(cov2x2),
        [pose_key, point_prev_key, point_cur_key],
        functools.partial(velocity_error, params),
    )
