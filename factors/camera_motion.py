"""Constant-velocity prior on three consecutive camera poses.

The camera is carried by a walker, whose motion changes little from one frame step to the next;
the network's per-frame ego-motion errors are far larger than that change. The error is the
change of the frame-to-frame motion, ``e = Local(D1, D2)`` with ``D1 = between(T0, T1)`` and
``D2 = between(T1, T2)`` (3, gtsam's tangent of ``D1``: ``[m, m, rad]`` per step, forward /
left / yaw), zero when the camera moves the same way in both steps. Conventions of
``FORMAT.md``; pose Jacobians use gtsam's body tangent ``[v_x, v_y, omega]``.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

__all__ = ["camera_cv_error_with_jacobians", "make_camera_constant_velocity_factor"]


def camera_cv_error_with_jacobians(T0: gtsam.Pose2, T1: gtsam.Pose2, T2: gtsam.Pose2,
                                   jacobians: bool = True):
    """``e = D1.localCoordinates(D2)`` (3,) and, if asked, ``[d e/d T0, d e/d T1, d e/d T2]``
    (each (3, 3))."""
    if not jacobians:
        D1, D2 = T0.between(T1), T1.between(T2)
        return np.asarray(D1.localCoordinates(D2)).reshape(3), None
    A0, A1 = np.zeros((3, 3), order="F"), np.zeros((3, 3), order="F")
    B1, B2 = np.zeros((3, 3), order="F"), np.zeros((3, 3), order="F")
    D1 = T0.between(T1, A0, A1)
    D2 = T1.between(T2, B1, B2)
    H1, H2 = np.zeros((3, 3), order="F"), np.zeros((3, 3), order="F")
    e = np.asarray(D1.localCoordinates(D2, H1, H2)).reshape(3)
    return e, [np.ascontiguousarray(H1 @ A0), np.ascontiguousarray(H1 @ A1 + H2 @ B1),
               np.ascontiguousarray(H2 @ B2)]


def _camera_cv_error(this, values, H):
    k = this.keys()
    T0, T1, T2 = values.atPose2(k[0]), values.atPose2(k[1]), values.atPose2(k[2])
    if H is None:
        return camera_cv_error_with_jacobians(T0, T1, T2, False)[0]
    e, J = camera_cv_error_with_jacobians(T0, T1, T2, True)
    H[0], H[1], H[2] = J
    return e


def make_camera_constant_velocity_factor(k0: int, k1: int, k2: int,
                                         sigmas) -> gtsam.CustomFactor:
    """Camera constant-velocity prior on the ``Pose2`` keys of three consecutive frames.

    ``sigmas`` (3,): standard deviations of the step-to-step change of the motion, forward (m),
    left (m) and yaw (rad), per step.
    """
    s = np.asarray(sigmas, dtype=np.float64).reshape(-1)
    if s.shape != (3,) or not all(math.isfinite(x) and x > 0 for x in s):
        raise ValueError(f"sigmas must be 3 positive numbers, got {sigmas!r}")
    return gtsam.CustomFactor(gtsam.noiseModel.Diagonal.Sigmas(s), [k0, k1, k2],
                              _camera_cv_error)
