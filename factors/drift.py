"""Learned priors that share a common-velocity drift variable ``V`` (Point2, world frame).

Boxes only ever show motion *relative* to the camera: adding one velocity to the camera and to
every pedestrian changes no observation. The network's absolute motions (ego-motion, relative
position of a track in the previous camera, track velocity) therefore err together, by one
velocity shared by camera and crowd that the boxes cannot reveal. These factors model that: each
prediction is taken to measure the motion *plus* ``V`` (metres per frame step, world frame),
with ``V`` a slowly varying variable of its own. Its prior then says how far the estimate may
drift, so the marginal covariances grow with the drift instead of shrinking as if every frame's
error were independent.

- ego-motion: ``e = Local(delta, between(T1, T2 + V))`` (3, body tangent of ``delta``);
- relative position: ``e = R1^T (P + V - t1) - p_rel`` (2, m, camera frame of T1);
- velocity: ``e = R1^T (P_cur - P_prev + V) - v_rel`` (2, m per step, camera frame of T1);

where ``T2 + V`` is ``T2`` translated by ``V`` in the world. Conventions of ``FORMAT.md``; pose
Jacobians use gtsam's body tangent ``[v_x, v_y, omega]``.
"""

from __future__ import annotations

import functools
import math

import gtsam
import numpy as np

from .learned_prior import _vec2, gaussian_noise

__all__ = [
    "ego_body_drift_error_with_jacobians",
    "ego_drift_error_with_jacobians",
    "make_ego_motion_body_drift_factor",
    "make_relative_position_body_drift_factor",
    "make_velocity_body_drift_factor",
    "relative_position_body_drift_error_with_jacobians",
    "velocity_body_drift_error_with_jacobians",
    "make_ego_motion_drift_factor",
    "make_relative_position_drift_factor",
    "make_velocity_drift_factor",
    "relative_position_drift_error_with_jacobians",
    "velocity_drift_error_with_jacobians",
]


def ego_drift_error_with_jacobians(delta: gtsam.Pose2, T1: gtsam.Pose2, T2: gtsam.Pose2,
                                   V: np.ndarray, jacobians: bool = True, scale: float = 1.0):
    """Ego-motion error with drift.

    Returns ``e`` (3,) = ``delta.localCoordinates(T1.between(T2 + scale V))`` (body tangent of
    ``delta``: m, m, rad) and, if asked, ``[d e/d T1 (3, 3), d e/d T2 (3, 3), d e/d V (3, 2)]``.
    ``scale``: how much of ``V`` this step carries (1; the sequence's one common drift
    variable of :mod:`hybrid_vb.batch` passes the step's network ego-motion std).
    """
    vx, vy = (scale * np.asarray(V, dtype=np.float64)).tolist()
    T2v = gtsam.Pose2(T2.x() + vx, T2.y() + vy, T2.theta())
    if not jacobians:
        return np.asarray(delta.localCoordinates(T1.between(T2v))).reshape(3), None
    D1 = np.zeros((3, 3), order="F")
    D2 = np.zeros((3, 3), order="F")
    Z = T1.between(T2v, D1, D2)
    Hd = np.zeros((3, 3), order="F")
    Hz = np.zeros((3, 3), order="F")
    e = np.asarray(delta.localCoordinates(Z, Hd, Hz)).reshape(3)
    J1 = Hz @ D1
    J2 = Hz @ D2
    c, s = math.cos(T2.theta()), math.sin(T2.theta())
    JV = scale * J2[:, :2] @ np.array([[c, s], [-s, c]])  # world dV -> body tangent of T2 + V
    return e, [np.ascontiguousarray(J1), np.ascontiguousarray(J2), np.ascontiguousarray(JV)]




def make_ego_motion_drift_factor(key_prev: int, key_cur: int, drift_key: int, delta_xyyaw,
                                 cov3x3, scale: float = 1.0) -> gtsam.CustomFactor:
    """Ego-motion prior ``between(T_prev, T_cur + scale V) ~ delta`` (3-dim, covariance
    ``cov3x3`` in the body tangent of ``delta``)."""
    return _drift_factor(ego_drift_error_with_jacobians, 2, gaussian_noise(cov3x3),
                         [key_prev, key_cur, drift_key], _pose_delta(delta_xyyaw), scale)


def relative_position_drift_error_with_jacobians(p_rel, pose: gtsam.Pose2, point, V,
                                                 jacobians: bool = True, scale: float = 1.0):
    """``e = R^T (P + scale V - t) - p_rel`` (2, m) and ``[d/d pose (2, 3), d/d P, d/d V
    (2, 2)]``."""
    c, s = math.cos(pose.theta()), math.sin(pose.theta())
    dx = point[0] + scale * V[0] - pose.x()
    dy = point[1] + scale * V[1] - pose.y()
    a, b = c * dx + s * dy, c * dy - s * dx
    e = np.array([a - p_rel[0], b - p_rel[1]])
    if not jacobians:
        return e, None
    Rt = np.array([[c, s], [-s, c]])
    return e, [np.array([[-1.0, 0.0, b], [0.0, -1.0, -a]]), Rt, scale * Rt]




def make_relative_position_drift_factor(pose_key: int, point_key: int, drift_key: int, p_rel,
                                        cov2x2, scale: float = 1.0) -> gtsam.CustomFactor:
    """Relative-position prior ``R^T (P + scale V - t) ~ p_rel`` (2-dim, metres, camera
    frame)."""
    return _drift_factor(relative_position_drift_error_with_jacobians, 1, gaussian_noise(cov2x2),
                         [pose_key, point_key, drift_key], _vec2("p_rel", p_rel), scale)


def velocity_drift_error_with_jacobians(v_rel, pose: gtsam.Pose2, p_prev, p_cur, V,
                                        jacobians: bool = True, scale: float = 1.0):
    """``e = R^T (P_cur - P_prev + scale V) - v_rel`` (2, m per step) and
    ``[d/d pose (2, 3), d/d P_prev, d/d P_cur, d/d V (2, 2)]``."""
    c, s = math.cos(pose.theta()), math.sin(pose.theta())
    dx = p_cur[0] - p_prev[0] + scale * V[0]
    dy = p_cur[1] - p_prev[1] + scale * V[1]
    a, b = c * dx + s * dy, c * dy - s * dx
    e = np.array([a - v_rel[0], b - v_rel[1]])
    if not jacobians:
        return e, None
    Rt = np.array([[c, s], [-s, c]])
    return e, [np.array([[0.0, 0.0, b], [0.0, 0.0, -a]]), -Rt, Rt.copy(), scale * Rt]




def make_velocity_drift_factor(pose_key: int, point_prev_key: int, point_cur_key: int,
                               drift_key: int, v_rel, cov2x2,
                               scale: float = 1.0) -> gtsam.CustomFactor:
    """Velocity prior ``R^T (P_cur - P_prev + scale V) ~ v_rel`` (2-dim, metres per frame
    step)."""
    return _drift_factor(velocity_drift_error_with_jacobians, 1, gaussian_noise(cov2x2),
                         [pose_key, point_prev_key, point_cur_key, drift_key],
                         _vec2("v_rel", v_rel), scale)


def _drift_error(error_fn, n_poses: int, const, scale: float, this, values, H):
    """The CustomFactor callback of every drift factor: ``error_fn(const, *values, jacobians,
    scale)`` with the factor's first ``n_poses`` keys read as Pose2, the rest as Point2."""
    vals = [values.atPose2(key) if i < n_poses else values.atPoint2(key)
            for i, key in enumerate(this.keys())]
    e, J = error_fn(const, *vals, H is not None, scale)
    if H is not None:
        for i, j in enumerate(J):
            H[i] = j
    return e


def _drift_factor(error_fn, n_poses: int, noise, keys, const, scale) -> gtsam.CustomFactor:
    return gtsam.CustomFactor(noise, list(keys), functools.partial(
        _drift_error, error_fn, n_poses, const, _scale(scale)))


def _pose_delta(delta_xyyaw) -> gtsam.Pose2:
    d = np.asarray(delta_xyyaw, dtype=np.float64).reshape(-1)
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise ValueError(f"delta_xyyaw must be 3 finite numbers, got {delta_xyyaw!r}")
    return gtsam.Pose2(*d.tolist())


def _scale(scale) -> float:
    s = float(scale)
    if not (math.isfinite(s) and s >= 0.0):
        raise ValueError(f"scale must be a finite number >= 0, got {scale!r}")
    return s


# ---------------------------------------------------------------- drift in the camera's frame
# The same priors with the common drift ``u`` (Point2) in the body frame of the previous camera
# T1 instead of the world: a forward-speed error of the network stays a forward error when the
# camera turns. Each prediction measures the motion plus ``scale u``:
# - ego-motion: ``e = Local(delta, U (T1^-1 T2))`` with ``U = Pose2(scale u, 0)`` (the step's
#   translation plus ``scale u`` in T1's frame);
# - relative position: ``e = R1^T (P - t1) + scale u - p_rel``;
# - velocity: ``e = R1^T (P_cur - P_prev) + scale u - v_rel``.


def ego_body_drift_error_with_jacobians(delta: gtsam.Pose2, T1: gtsam.Pose2, T2: gtsam.Pose2,
                                        u: np.ndarray, jacobians: bool = True,
                                        scale: float = 1.0):
    """Ego-motion error with a drift ``u`` in T1's frame: ``e`` (3,) and, if asked,
    ``[d e/d T1 (3, 3), d e/d T2 (3, 3), d e/d u (3, 2)]``."""
    ux, uy = (scale * np.asarray(u, dtype=np.float64)).tolist()
    U = gtsam.Pose2(ux, uy, 0.0)
    if not jacobians:
        return np.asarray(delta.localCoordinates(U.compose(T1.between(T2)))).reshape(3), None
    D1 = np.zeros((3, 3), order="F")
    D2 = np.zeros((3, 3), order="F")
    Z = T1.between(T2, D1, D2)
    HU = np.zeros((3, 3), order="F")
    HZ = np.zeros((3, 3), order="F")
    W = U.compose(Z, HU, HZ)
    Hd = np.zeros((3, 3), order="F")
    Hw = np.zeros((3, 3), order="F")
    e = np.asarray(delta.localCoordinates(W, Hd, Hw)).reshape(3)
    A = Hw @ HZ
    # U's tangent at zero rotation is its translation: d U / d u = [scale I; 0]
    return e, [np.ascontiguousarray(A @ D1), np.ascontiguousarray(A @ D2),
               np.ascontiguousarray(scale * (Hw @ HU)[:, :2])]




def make_ego_motion_body_drift_factor(key_prev: int, key_cur: int, drift_key: int, delta_xyyaw,
                                      cov3x3, scale: float = 1.0) -> gtsam.CustomFactor:
    """Ego-motion prior with a drift in T_prev's frame (module comment above)."""
    return _drift_factor(ego_body_drift_error_with_jacobians, 2, gaussian_noise(cov3x3),
                         [key_prev, key_cur, drift_key], _pose_delta(delta_xyyaw), scale)


def relative_position_body_drift_error_with_jacobians(p_rel, pose: gtsam.Pose2, point, u,
                                                      jacobians: bool = True,
                                                      scale: float = 1.0):
    """``e = R^T (P - t) + scale u - p_rel`` (2, m) and ``[d/d pose (2, 3), d/d P, d/d u]``."""
    c, s = math.cos(pose.theta()), math.sin(pose.theta())
    dx, dy = point[0] - pose.x(), point[1] - pose.y()
    a, b = c * dx + s * dy, c * dy - s * dx
    e = np.array([a + scale * u[0] - p_rel[0], b + scale * u[1] - p_rel[1]])
    if not jacobians:
        return e, None
    Rt = np.array([[c, s], [-s, c]])
    return e, [np.array([[-1.0, 0.0, b], [0.0, -1.0, -a]]), Rt, scale * np.eye(2)]




def make_relative_position_body_drift_factor(pose_key: int, point_key: int, drift_key: int,
                                             p_rel, cov2x2,
                                             scale: float = 1.0) -> gtsam.CustomFactor:
    """Relative-position prior with a drift in the camera's frame (module comment above)."""
    return _drift_factor(relative_position_body_drift_error_with_jacobians, 1,
                         gaussian_noise(cov2x2), [pose_key, point_key, drift_key],
                         _vec2("p_rel", p_rel), scale)


def velocity_body_drift_error_with_jacobians(v_rel, pose: gtsam.Pose2, p_prev, p_cur, u,
                                             jacobians: bool = True, scale: float = 1.0):
    """``e = R^T (P_cur - P_prev) + scale u - v_rel`` (2, m per step) and
    ``[d/d pose (2, 3), d/d P_prev, d/d P_cur, d/d u (2, 2)]``."""
    c, s = math.cos(pose.theta()), math.sin(pose.theta())
    dx, dy = p_cur[0] - p_prev[0], p_cur[1] - p_prev[1]
    a, b = c * dx + s * dy, c * dy - s * dx
    e = np.array([a + scale * u[0] - v_rel[0], b + scale * u[1] - v_rel[1]])
    if not jacobians:
        return e, None
    Rt = np.array([[c, s], [-s, c]])
    return e, [np.array([[0.0, 0.0, b], [0.0, 0.0, -a]]), -Rt, Rt.copy(), scale * np.eye(2)]




def make_velocity_body_drift_factor(pose_key: int, point_prev_key: int, point_cur_key: int,
                                    drift_key: int, v_rel, cov2x2,
                                    scale: float = 1.0) -> gtsam.CustomFactor:
    """Velocity prior with a drift in the camera's frame (module comment above)."""
    return _drift_factor(velocity_body_drift_error_with_jacobians, 1, gaussian_noise(cov2x2),
                         [pose_key, point_prev_key, point_cur_key, drift_key],
                         _vec2("v_rel", v_rel), scale)
