"""Probe helpers: hooks that move the network's input state onto another camera trajectory
(``OnlineCore(guide=...)``, ``run_rollout(guide=...)``), to measure what a network that knew
the camera's motion (from odometry, or exactly) would give without retraining one.

:func:`camera_guide` re-anchors the state of frame t on a camera pose ``c*_t``: every track's
position keeps its place relative to the camera (``p' = c*_t c_t^-1 p``), its last displacement
ends there (``v' = p' - (p - v)``: the state of t comes from the guided state of t - 1, so
``p - v`` is already in the guided frame), and the previous ego-motion becomes
``c*_{t-1}^-1 c*_t``. With ``feedback="network"`` (the shipped setting) the network then rolls
on from that state.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from hybrid_vb import geometry as geo


def _move(a_old, a_new, p):
    """Point(s) ``p`` of the old world frame moved with the camera ``a_old -> a_new``."""
    return geo.transform_from(a_new, geo.transform_to(a_old, p))


def camera_guide(pose_of, parts=("tracks", "step")):
    """The state hook for a camera trajectory ``pose_of(t, old_cam (3,), old_step (3,)) ->
    new pose (3,)`` (``old_step``: the network's own step into t in the frame of t - 1).
    ``parts``: what the network is told, "tracks" (the pose, with every track re-anchored: its
    displacement relative to the camera changes) and / or "step" (the camera's last step)."""
    last = {}  # t - 1: its guided camera

    def guide(t, st):
        old = st.cam[0].double().numpy()
        prev = last.get(t - 1)
        step = geo.pose_between(prev, old) if prev is not None else np.zeros(3)
        new = np.asarray(pose_of(t, old, step), dtype=np.float64)
        if not np.isfinite(new).all():
            return st
        p, v = st.pos.clone(), st.vel.clone()
        c, e = st.cam.clone(), st.prev_ego.clone()
        if prev is not None and "step" in parts:
            e[0] = torch.as_tensor(geo.pose_between(prev, new), dtype=e.dtype)
        last[t] = new
        last.pop(t - 2, None)
        if "tracks" not in parts:
            return replace(st, prev_ego=e)
        for n in np.flatnonzero(st.has_state[0].numpy()):
            q = p[0, n].double().numpy()
            p[0, n] = torch.as_tensor(_move(old, new, q), dtype=p.dtype)
            if prev is not None and bool(st.has_vel[0, n]):
                w = v[0, n].double().numpy()
                v[0, n] = torch.as_tensor(_move(old, new, q) - (q - w), dtype=v.dtype)
        c[0] = torch.as_tensor(new, dtype=c.dtype)
        return replace(st, cam=c, pos=p, vel=v, prev_ego=e)

    return guide


def truth_guide(seq, parts=("tracks", "step")):
    """The state's camera is the true one (FORMAT.md's first-camera frame): the oracle."""
    from hybrid_vb.metrics import gt_in_first_camera

    cam = gt_in_first_camera(seq)[0]
    return camera_guide(lambda t, old, step: cam[t], parts)


def odometry_guide(seq):
    """The state's camera follows the file's odometry: a full reading replaces the network's
    step, a yaw-only (gyroscope) reading replaces its turn; no reading keeps the network's."""
    odo = seq.odometry
    poses = {}

    def pose_of(t, old, step):
        if t == 0:
            poses[0] = np.zeros(3)
            return poses[0]
        r = odo[t - 1]
        s = r if np.isfinite(r).all() else np.r_[step[:2], r[2]] if np.isfinite(r[2]) else step
        poses[t] = geo.pose_compose(poses[t - 1], s)
        poses.pop(t - 2, None)
        return poses[t]

    return camera_guide(pose_of)
