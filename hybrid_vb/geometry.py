"""Ground-plane geometry in the conventions of FORMAT.md, for numpy and torch alike.

Every function takes numpy arrays or torch tensors (never a mix) and returns the same kind,
batched over any leading dimensions, and differentiable under torch. torch is never imported
here: the array namespace is chosen from the argument's type, so ``factors`` and ``data`` can
use this module without torch installed.

Conventions (FORMAT.md, binding):

- A pose ``[..., 3] = [x, y, yaw]`` is ``gtsam.Pose2(x, y, yaw)``: camera-to-world on the
  ground plane, yaw counter-clockwise from world +x, radians.
- Camera ground frame: x forward (optical axis), y left. ``transform_to(T, p) = R^T (p - t)``.
- Pinhole frame: X right, Y down, Z forward. A point ``(a forward, b left)`` at height ``z``
  seen from a camera at height ``camera_height``: ``X = -b, Y = camera_height - z, Z = a``;
  ``u = fx X / Z + cx``, ``v = fy Y / Z + cy``.
- A pedestrian is a vertical segment ``[0, h]`` of width ``w``; its box centre is the
  projection of the half-height point ``[x, y, h / 2]``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "wrap_angle",
    "rot2",
    "pose_compose",
    "pose_inverse",
    "pose_between",
    "transform_to",
    "transform_from",
    "project_point",
    "project_half_height",
    "box_from_ground",
    "box_centre",
    "backproject_at_height",
    "backproject_box_centre",
    "backproject_foot",
    "rotate_cov_world",
    "ego_cov_to_tangent",
    "relative_to_next",
]


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")


class _NumpyOps:
    @staticmethod
    def stack(xs, axis=-1):
        return np.stack(xs, axis=axis)

    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    atan2 = staticmethod(np.arctan2)
    where = staticmethod(np.where)


class _TorchOps:
    @staticmethod
    def stack(xs, axis=-1):
        import torch

        return torch.stack(xs, dim=axis)

    @staticmethod
    def sin(x):
        return x.sin()

    @staticmethod
    def cos(x):
        return x.cos()

    @staticmethod
    def atan2(y, x):
        import torch

        return torch.atan2(y, x)

    @staticmethod
    def where(c, a, b):
        import torch

        return torch.where(c, a, b)


def _ops(x: Any):
    return _TorchOps if _is_torch(x) else _NumpyOps


def _num(x: Any):
    """numpy inputs become float64 arrays; tensors pass through."""
    return x if _is_torch(x) else np.asarray(x, dtype=np.float64)


def wrap_angle(a):
    """Wrap angles to [-pi, pi). Shape preserved."""
    a = _num(a)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def rot2(yaw):
    """Rotation matrices ``[..., 2, 2]`` of angles ``[...]`` (radians)."""
    yaw = _num(yaw)
    o = _ops(yaw)
    c, s = o.cos(yaw), o.sin(yaw)
    return o.stack([o.stack([c, -s]), o.stack([s, c])], axis=-2)


def pose_compose(a, b):
    """``a * b`` for poses ``[..., 3]`` (gtsam ``Pose2.compose``); yaw wrapped."""
    a, b = _num(a), _num(b)
    o = _ops(a)
    c, s = o.cos(a[..., 2]), o.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return o.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])])


def pose_inverse(a):
    """``a^-1`` for poses ``[..., 3]`` (gtsam ``Pose2.inverse``)."""
    a = _num(a)
    o = _ops(a)
    c, s = o.cos(a[..., 2]), o.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = -(-s * a[..., 0] + c * a[..., 1])
    return o.stack([x, y, wrap_angle(-a[..., 2])])


def poses_in_first_frame(poses):
    """Poses ``[T, 3]`` moved into the frame of the first one (``poses[0]^-1 * poses[t]``;
    row 0 becomes the identity): a sequence's true camera path as the estimator's world frame
    holds it."""
    poses = _num(poses)
    return pose_compose(pose_inverse(poses[0])[None], poses)


def pose_between(a, b):
    """``a^-1 * b`` for poses ``[..., 3]`` (gtsam ``Pose2.between``): ego-motion a -> b,
    expressed in the frame of ``a``."""
    a, b = _num(a), _num(b)
    o = _ops(a)
    c, s = o.cos(a[..., 2]), o.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return o.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[..., 2] - a[..., 2])])


def pose_log(a) -> np.ndarray:
    """SE(2) logarithm ``[vx, vy, w]`` of poses ``[..., 3]`` (gtsam ``Pose2.Logmap``), numpy."""
    a = np.asarray(a, dtype=np.float64)
    w = wrap_angle(a[..., 2])
    small = np.abs(w) < 1e-10
    ws = np.where(small, 1.0, w)
    # V^-1 with V = [[sin w, -(1 - cos w)], [1 - cos w, sin w]] / w
    half = 0.5 * ws
    cot = np.where(small, 0.0, half / np.tan(np.where(small, 1.0, half)))
    vx = np.where(small, a[..., 0], cot * a[..., 0] + half * a[..., 1])
    vy = np.where(small, a[..., 1], -half * a[..., 0] + cot * a[..., 1])
    return np.stack([vx, vy, w], axis=-1)


def pose_exp(v) -> np.ndarray:
    """SE(2) exponential of tangent vectors ``[..., 3]`` (gtsam ``Pose2.Expmap``), numpy."""
    v = np.asarray(v, dtype=np.float64)
    w = v[..., 2]
    small = np.abs(w) < 1e-10
    ws = np.where(small, 1.0, w)
    sw, cw = np.sin(ws) / ws, (1.0 - np.cos(ws)) / ws
    x = np.where(small, v[..., 0], sw * v[..., 0] - cw * v[..., 1])
    y = np.where(small, v[..., 1], cw * v[..., 0] + sw * v[..., 1])
    return np.stack([x, y, wrap_angle(w)], axis=-1)


def pose_interpolate(a, b, s) -> np.ndarray:
    """Poses ``[..., 3]`` a share ``s`` (``[...]``; 0 gives ``a``, 1 gives ``b``, beyond 1
    extrapolates) along the SE(2) geodesic from ``a`` to ``b``: ``a * Exp(s Log(a^-1 b))``."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)[..., None]
    return pose_compose(a, pose_exp(s * pose_log(pose_between(a, b))))


def transform_to(pose, p):
    """World points ``p [..., 2]`` into the ground frame of ``pose [..., 3]``:
    ``R^T (p - t)`` (gtsam ``Pose2.transformTo``). Broadcasts ``pose`` against ``p``."""
    pose, p = _num(pose), _num(p)
    o = _ops(p)
    c, s = o.cos(pose[..., 2]), o.sin(pose[..., 2])
    dx, dy = p[..., 0] - pose[..., 0], p[..., 1] - pose[..., 1]
    return o.stack([c * dx + s * dy, -s * dx + c * dy])


def transform_from(pose, p):
    """Points ``p [..., 2]`` in the ground frame of ``pose [..., 3]`` to world:
    ``R p + t`` (gtsam ``Pose2.transformFrom``)."""
    pose, p = _num(pose), _num(p)
    o = _ops(p)
    c, s = o.cos(pose[..., 2]), o.sin(pose[..., 2])
    return o.stack([pose[..., 0] + c * p[..., 0] - s * p[..., 1],
                    pose[..., 1] + s * p[..., 0] + c * p[..., 1]])


def _k(intrinsics):
    K = _num(intrinsics)
    return K[..., 0, 0], K[..., 1, 1], K[..., 0, 2], K[..., 1, 2]


def project_point(p_cam, z, camera_height, intrinsics):
    """Pixel ``[..., 2] = (u, v)`` of a point at height ``z`` (m) above ground whose
    camera-ground coordinates are ``p_cam [..., 2] = (a forward, b left)`` (m).

    Valid for ``a > 0`` (in front of the camera); no guard is applied here.
    ``intrinsics [..., 3, 3]`` (pixels), ``camera_height`` and ``z`` broadcast (m).
    """
    p_cam = _num(p_cam)
    o = _ops(p_cam)
    fx, fy, cx, cy = _k(intrinsics)
    X = -p_cam[..., 1]
    Y = camera_height - z
    Z = p_cam[..., 0]
    return o.stack([fx * X / Z + cx, fy * Y / Z + cy])


def project_half_height(p_cam, pedestrian_height, camera_height, intrinsics):
    """Box centre ``[..., 2]`` (pixels) of a pedestrian standing at ``p_cam [..., 2]``
    (camera ground frame, m): the projection of ``[a, b, h / 2]``."""
    return project_point(p_cam, 0.5 * _num_like(pedestrian_height, p_cam), camera_height,
                         intrinsics)


def _num_like(v, ref):
    if _is_torch(ref):
        return v
    return np.asarray(v, dtype=np.float64)


def box_from_ground(p_cam, pedestrian_height, pedestrian_width, camera_height, intrinsics):
    """Box ``[..., 4] = [u_min, v_min, u_max, v_max]`` (pixels) of a vertical segment of
    height ``pedestrian_height`` and width ``pedestrian_width`` (m) standing at ``p_cam``
    (camera ground frame, m), facing the camera. Its centre is ``project_half_height``."""
    p_cam = _num(p_cam)
    o = _ops(p_cam)
    fx, fy, cx, cy = _k(intrinsics)
    Z = p_cam[..., 0]
    uc = -fx * p_cam[..., 1] / Z + cx
    half_w = 0.5 * fx * pedestrian_width / Z
    v_top = fy * (camera_height - pedestrian_height) / Z + cy
    v_bot = fy * camera_height / Z + cy
    return o.stack([uc - half_w, v_top, uc + half_w, v_bot])


def box_centre(boxes):
    """Centres ``[..., 2]`` of boxes ``[..., 4]`` (pixels)."""
    boxes = _num(boxes)
    o = _ops(boxes)
    return o.stack([0.5 * (boxes[..., 0] + boxes[..., 2]), 0.5 * (boxes[..., 1] + boxes[..., 3])])


def backproject_at_height(uv, z, camera_height, intrinsics):
    """Camera-ground position ``[..., 2] = (a, b)`` (m) of the point at height ``z`` whose
    pixel is ``uv [..., 2]``. Inverse of ``project_point``.

    Singular when the pixel row equals the horizon (``v = cy``) or when ``z == camera_height``;
    points above the horizon row for ``z < camera_height`` come out with negative depth.
    """
    uv = _num(uv)
    o = _ops(uv)
    fx, fy, cx, cy = _k(intrinsics)
    depth = fy * (camera_height - z) / (uv[..., 1] - cy)
    return o.stack([depth, -(uv[..., 0] - cx) * depth / fx])


def backproject_box_centre(uv, pedestrian_height, camera_height, intrinsics):
    """Camera-ground position (m) of a pedestrian of height ``pedestrian_height`` whose box
    centre is ``uv [..., 2]`` (pixels): the half-height-point back-projection."""
    return backproject_at_height(uv, 0.5 * _num_like(pedestrian_height, uv), camera_height,
                                 intrinsics)


def backproject_foot(boxes, camera_height, intrinsics):
    """Camera-ground position (m) of the feet of boxes ``[..., 4]``: the bottom-centre pixel
    back-projected onto the ground (z = 0). Needs no pedestrian height."""
    boxes = _num(boxes)
    o = _ops(boxes)
    uv = o.stack([0.5 * (boxes[..., 0] + boxes[..., 2]), boxes[..., 3]])
    return backproject_at_height(uv, 0.0 * boxes[..., 3], camera_height, intrinsics)


def ego_cov_to_tangent(ego, cov):
    """Covariance of an ego-motion ``[dx, dy, dyaw]`` given as a plain vector (errors in the
    camera frame of t - 1, as the network predicts it) -> gtsam's ``Pose2`` tangent at that
    ego-motion (the noise of ``BetweenFactorPose2``): ``M cov M^T`` with
    ``M = blkdiag(R(dyaw)^T, 1)``, exact to first order."""
    ego, cov = _num(ego), _num(cov)
    o = _ops(cov)
    c, s = o.cos(ego[..., 2]), o.sin(ego[..., 2])
    zero, one = 0.0 * c, 0.0 * c + 1.0
    M = o.stack([o.stack([c, s, zero]), o.stack([-s, c, zero]), o.stack([zero, zero, one])],
                axis=-2)
    Mt = M.swapaxes(-1, -2) if not _is_torch(M) else M.transpose(-1, -2)
    return M @ cov @ Mt


def rotate_cov_world(cov_body, yaw):
    """Pose covariance ``[..., 3, 3]`` from gtsam's body frame to world axes:
    ``B Sigma B^T`` with ``B = blkdiag(R(yaw), 1)``."""
    cov_body, yaw = _num(cov_body), _num(yaw)
    o = _ops(cov_body)
    c, s = o.cos(yaw), o.sin(yaw)
    zero, one = 0.0 * c, 0.0 * c + 1.0
    B = o.stack([o.stack([c, -s, zero]), o.stack([s, c, zero]), o.stack([zero, zero, one])],
                axis=-2)
    Bt = B.swapaxes(-1, -2) if not _is_torch(B) else B.transpose(-1, -2)
    return B @ cov_body @ Bt


def relative_to_next(ego, p, cov):
    """A point ``p`` (2,) with covariance ``cov`` (2, 2), both in the camera ground frame of
    t - 1, into the frame of camera t, which is ``ego = [dx, dy, dyaw]`` (3,) in t - 1's
    frame: ``(transform_to(ego, p), R(dyaw)^T cov R(dyaw))`` (metres, metres^2; numpy). The
    ego-motion's own error is not added: the point is held against camera t as the network
    placed it there."""
    x, y, yaw = np.asarray(ego, dtype=np.float64).reshape(3).tolist()
    px, py = np.asarray(p, dtype=np.float64).reshape(2).tolist()
    c, s = math.cos(yaw), math.sin(yaw)  # in scalars: it runs for every track of a frame
    dx, dy = px - x, py - y
    R = np.array([[c, -s], [s, c]])
    return np.array([c * dx + s * dy, -s * dx + c * dy]), R.T @ np.asarray(cov, np.float64) @ R
