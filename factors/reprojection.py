"""Bounding-box-centre reprojection factor on (Pose2, Point2).

A pedestrian standing at world ground point ``P`` is seen through its half-height point
``[P, h/2]``; the centre of its box is the pinhole projection of that point from a camera at
pose ``T = gtsam.Pose2(x, y, yaw)`` (camera-to-world) and height ``camera_height``
(conventions of ``FORMAT.md``):

- camera ground frame: ``(a, b) = T.transformTo(P) = R(yaw)^T (P - t)``, a forward, b left;
- pinhole frame: ``X = -b``, ``Y = camera_height - h/2``, ``Z = a``;
- pixel: ``u = fx X / Z + cx``, ``v = fy Y / Z + cy``.

The callback uses scalar float math (no ``transformTo`` call, two small array allocations
for the Jacobians) because it runs hundreds of times per frame.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import gtsam
import numpy as np

__all__ = [
    "ReprojectionParams",
    "make_reprojection_factor",
    "project_ground_points",
    "reprojection_error",
    "reprojection_error_with_jacobians",
    "reprojection_params",
]


class ReprojectionParams(NamedTuple):
    """Constants of one reprojection factor (all float, bound into the callback).

    Attributes
    ----------
    fx, fy, cx, cy : float
        Pinhole intrinsics, pixels.
    y_opt : float
        Optical-frame height offset ``camera_height - half_height``, metres (Y, down).
    u_m, v_m : float
        Measured box centre, pixels.
    min_depth : float
        Cheirality threshold on the forward depth ``a``, metres.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    y_opt: float
    u_m: float
    v_m: float
    min_depth: float


def reprojection_params(
    measured_uv, intrinsics, camera_height: float, half_height: float, min_depth: float = 0.1
) -> ReprojectionParams:
    """Validate the inputs of a reprojection factor and pack them as floats.

    Parameters
    ----------
    measured_uv : array_like, shape (2,)
        Measured box centre ``[u, v]``, pixels.
    intrinsics : array_like, shape (3, 3)
        Pinhole matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
    camera_height, half_height : float
        Optical-centre height and the observed point's height above ground, metres.
    min_depth : float
        Positive cheirality threshold on the forward depth, metres.

    Returns
    -------
    ReprojectionParams
    """
    K = np.asarray(intrinsics, dtype=np.float64)
    uv = np.asarray(measured_uv, dtype=np.float64).reshape(-1)
    if K.shape != (3, 3) or not math.isfinite(float(K.sum())):  # a sum is NaN / inf if any is
        raise ValueError(f"intrinsics must be a finite 3x3 matrix, got shape {K.shape}")
    if uv.shape != (2,) or not math.isfinite(float(uv[0] + uv[1])):
        raise ValueError(f"measured_uv must be 2 finite pixels, got {measured_uv!r}")
    if not (math.isfinite(min_depth) and min_depth > 0.0):
        raise ValueError(f"min_depth must be positive, got {min_depth!r}")
    if not (math.isfinite(camera_height) and math.isfinite(half_height)):
        raise ValueError("camera_height and half_height must be finite")
    return ReprojectionParams(
        float(K[0, 0]),
        float(K[1, 1]),
        float(K[0, 2]),
        float(K[1, 2]),
        float(camera_height) - float(half_height),
        float(uv[0]),
        float(uv[1]),
        float(min_depth),
    )


def reprojection_error_with_jacobians(
    params: ReprojectionParams, pose: gtsam.Pose2, point: np.ndarray, jacobians: bool = True
):
    """Reprojection error of the half-height point and, optionally, its Jacobians.

    Parameters
    ----------
    params : ReprojectionParams
    pose : gtsam.Pose2
        Camera-to-world pose ``(x, y, yaw)``.
    point : np.ndarray, shape (2,)
        Pedestrian ground position, world frame, metres.
    jacobians : bool
        Whether to compute the Jacobians.

    Returns
    -------
    e : np.ndarray, shape (2,), float64
        ``project(T.transformTo(P), z = h/2) - measured_uv``, pixels, image frame. Where the
        forward depth ``a < min_depth`` the projection uses ``min_depth`` and adds the finite
        cheirality penalty ``(fx / min_depth) (min_depth - a) [1, 1]`` (continuous at
        ``a = min_depth``, never NaN).
    J : list of np.ndarray or None
        ``[d e / d pose (2, 3), d e / d point (2, 2)]``; the pose tangent is gtsam's
        ``[v_x, v_y, omega]`` in the body frame. ``None`` when ``jacobians`` is False.
    """
    fx, fy, cx, cy, y_opt, u_m, v_m, md = params
    th = pose.theta()
    c = math.cos(th)
    s = math.sin(th)
    px, py = point.tolist()
    dx = px - pose.x()
    dy = py - pose.y()
    a = c * dx + s * dy
    b = c * dy - s * dx
    if a >= md:
        ia = 1.0 / a
        e = np.array([cx - fx * b * ia - u_m, cy + fy * y_opt * ia - v_m])
        if not jacobians:
            return e, None
        ub = -fx * ia  # du/db; dv/db = 0
        ua = -ub * b * ia  # du/da
        va = -fy * y_opt * ia * ia  # dv/da
    else:
        g = fx / md
        pen = g * (md - a)
        e = np.array([cx - g * b - u_m + pen, cy + fy * y_opt / md - v_m + pen])
        if not jacobians:
            return e, None
        ua = ub = va = -g
    # chain rule through d(a, b)/d pose = [[-1, 0, b], [0, -1, -a]], d(a, b)/d P = R^T
    J_pose = np.array([[-ua, -ub, ua * b - ub * a], [-va, 0.0, va * b]])
    J_point = np.array([[ua * c - ub * s, ua * s + ub * c], [va * c, va * s]])
    return e, [J_pose, J_point]


def reprojection_error(params: ReprojectionParams, this, values, H) -> np.ndarray:
    """CustomFactor callback on keys ``(pose: Pose2, point: Point2)``.

    Returns the unwhitened error, shape (2,), pixels, image frame (see
    :func:`reprojection_error_with_jacobians`); fills ``H[0]`` (2, 3) and ``H[1]`` (2, 2)
    when ``H`` is not None.
    """
    keys = this.keys()
    if H is None:
        return reprojection_error_with_jacobians(
            params, values.atPose2(keys[0]), values.atPoint2(keys[1]), False
        )[0]
    e, J = reprojection_error_with_jacobians(
        params, values.atPose2(keys[0]), values.atPoint2(keys[1]), True
    )
    H[0] = J[0]
    H[1] = J[1]
    return e


def make_reprojection_factor(
    pose_key: int,
    point_key: int,
    measured_uv,
    intrinsics,
    camera_height: float,
    half_height: float,
    sigma_px: float,
    huber_k: float | None = None,
    min_depth: float = 0.1,
    sigma_v_px: float | None = None,
) -> gtsam.CustomFactor:
    """Box-centre reprojection factor between a camera pose and a pedestrian position.

    Parameters
    ----------
    pose_key, point_key : int
        Keys of the camera ``Pose2`` and the pedestrian ``Point2`` (world frame).
    measured_uv : array_like, shape (2,)
        Measured box centre, pixels.
    intrinsics : array_like, shape (3, 3)
        Pinhole matrix, pixels.
    camera_height, half_height : float
        Optical-centre height and pedestrian half height above ground, metres.
    sigma_px : float
        Pixel standard deviation (> 0), isotropic unless ``sigma_v_px`` is given.
    huber_k : float or None
        Huber threshold in whitened units; None for a plain Gaussian.
    min_depth : float
        Cheirality threshold on the forward depth, metres.
    sigma_v_px : float or None
        Standard deviation of the row ``v`` alone (>= ``sigma_px``), e.g. widened by the
        uncertainty of the pedestrian's height; the column keeps ``sigma_px``.

    Returns
    -------
    gtsam.CustomFactor
        2-dim factor with error :func:`reprojection_error`.
    """
    params = reprojection_params(measured_uv, intrinsics, camera_height, half_height, min_depth)
    if not (math.isfinite(sigma_px) and sigma_px > 0.0):
        raise ValueError(f"sigma_px must be positive, got {sigma_px!r}")
    if sigma_v_px is None:
        noise = gtsam.noiseModel.Isotropic.Sigma(2, float(sigma_px))
    else:
        if not (math.isfinite(sigma_v_px) and sigma_v_px > 0.0):
            raise ValueError(f"sigma_v_px must be positive, got {sigma_v_px!r}")
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([sigma_px, sigma_v_px], float))
    if huber_k is not None:
        if not (math.isfinite(huber_k) and huber_k > 0.0):
            raise ValueError(f"huber_k must be positive, got {huber_k!r}")
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(float(huber_k)), noise
        )
    return gtsam.CustomFactor(
        noise, [pose_key, point_key], functools.partial(reprojection_error, params)
    )


def project_ground_points(
    pose_xyyaw, points, intrinsics, camera_height: float, half_heights
) -> np.ndarray:
    """Project ground points, lifted to their half heights, into the image (no guard).

    Parameters
    ----------
    pose_xyyaw : array_like, shape (3,)
        Camera pose ``[x, y, yaw]`` (camera-to-world), metres and radians.
    points : array_like, shape (N, 2)
        World ground positions, metres.
    intrinsics : array_like, shape (3, 3)
        Pinhole matrix, pixels.
    camera_height : float
        Optical-centre height, metres.
    half_heights : float or array_like, shape (N,)
        Height of the projected point above ground, metres.

    Returns
    -------
    np.ndarray, shape (N, 2)
        Pixels ``[u, v]``; inf/NaN or mirrored values for points at or behind the camera.
    """
    x, y, yaw = np.asarray(pose_xyyaw, dtype=np.float64).reshape(3)
    P = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    K = np.asarray(intrinsics, dtype=np.float64)
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = P[:, 0] - x, P[:, 1] - y
    a = c * dx + s * dy
    b = c * dy - s * dx
    Y = camera_height - np.asarray(half_heights, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * (-b) / a + K[0, 2]
        v = K[1, 1] * Y / a + K[1, 2]
    return np.stack([u, v * np.ones_like(u)], axis=-1)
