"""What the online estimator does when a frame fails (FORMAT.md, "Failures on one frame").

- :func:`restart`: the smoother or GTSAM failed on frame t: the frame keeps the network's
  estimate (:func:`reanchored` on the estimate of t - 1) and a fresh window starts there,
  anchored by priors on it;
- :func:`hold`: the network itself failed: the frame keeps the last estimate and a fresh
  window starts there (the network goes on from its state of t - 1);
- :func:`check_estimate`: the test a refined estimate passes before it is kept.

Every kept covariance is symmetric positive definite (the first camera's gauge: positive
semi-definite); a track without one is left out.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from . import geometry as geo
from .model.rollout import State
from .records import FrameRecord, add_drift, drift_variance, is_spd, sym, yaw_drift_variance
from .smoother import SmootherConfig, SmootherFailure, WindowSmoother


def check_estimate(est, first: bool = False) -> None:
    """Raise :class:`SmootherFailure` unless ``est`` (an :class:`~hybrid_vb.smoother.Estimate`)
    is finite with symmetric positive definite covariances (the first camera's, the gauge,
    positive semi-definite). Symmetrises the covariances in place."""
    est.cam_cov = sym(est.cam_cov)
    if not (np.isfinite(est.cam).all() and is_spd(est.cam_cov, semi=first)):
        raise SmootherFailure("camera estimate not finite or its covariance not positive "
                              "definite")
    for n in est.pos:
        est.pos_cov[n] = sym(est.pos_cov[n])
        if not (np.isfinite(est.pos[n]).all() and is_spd(est.pos_cov[n])):
            raise SmootherFailure(f"track {n}: position not finite or its covariance not "
                                  "positive definite")


def restart(rec: FrameRecord, last: FrameRecord | None, raw: State, N: int,
            cfg: SmootherConfig, window) -> tuple[WindowSmoother, State]:
    """Frame ``rec.t`` keeps the network's estimate ``raw`` (the last recorded pose where the
    network gave nothing finite; only tracks with a finite position and a positive definite
    covariance); a fresh window starts there, anchored by priors on that estimate. Where even
    that window cannot be built, a bare one holds the pose alone. ``N``: the slots of
    ``raw``; ``window(t, cam, cam_cov, pos, cov)``: :func:`fresh_window` for these tracks,
    returning the window and the tracks it holds. Returns the window and the network's next
    input state."""
    t = rec.t
    rec.clear()
    cam = raw.cam[0].double().numpy()
    cam_cov = sym(raw.cam_cov[0].double().numpy())
    if not (np.isfinite(cam).all() and is_spd(cam_cov, semi=True)):
        prev = last.camera if t > 0 else np.zeros(3)
        cam = prev if np.isfinite(prev).all() else np.zeros(3)
        cam_cov = np.eye(3)
    active = [int(n) for n in np.flatnonzero(raw.has_state[0, :N].numpy())]
    pos = {n: raw.pos[0, n].double().numpy() for n in active}
    cov = {n: sym(raw.pos_cov[0, n].double().numpy()) for n in active}
    good = {n: p for n, p in pos.items() if np.isfinite(p).all() and is_spd(cov[n])}
    rec.record(cam, cam_cov, good, cov)
    add_drift(rec, cfg)
    sm, good = window(t, cam, cam_cov, good, cov)
    return sm, sanitized(raw, cam, cam_cov, good, cov)


def reanchored(raw: State, prev: State, last_cam, step) -> State:
    """The network's estimate of frame t, ``raw`` (made from its input state ``prev`` of
    t - 1), moved rigidly so that its camera of t - 1 lies on ``last_cam`` (3,), the estimate
    recorded for t - 1, with camera t at ``last_cam`` composed with ``step`` (3,) (the
    odometry's reading where there is one, else the network's own step). Positions, velocities
    and covariances move with the same rotation; ``raw`` unchanged where anything is not
    finite. With ``feedback="network"`` the network's rollout drifts away from the refined
    estimate (by metres over a sequence); a restart from ``raw`` as it is would drop what the
    window had held (an odometry's scale above all)."""
    prev_cam = prev.cam[0].double().numpy()
    last_cam = np.asarray(last_cam, dtype=np.float64)
    step = np.asarray(step, dtype=np.float64)
    if not (np.isfinite(prev_cam).all() and np.isfinite(last_cam).all()):
        return raw
    if not np.isfinite(step).all():
        step = geo.pose_between(prev_cam, raw.cam[0].double().numpy())
        if not np.isfinite(step).all():
            return raw
    dt = raw.cam.dtype
    R = torch.from_numpy(geo.rot2(float(last_cam[2] - prev_cam[2]))).to(dt)
    G = torch.eye(3, dtype=dt)
    G[:2, :2] = R
    pos = raw.pos.clone()
    pos[0] = torch.from_numpy(geo.transform_from(
        last_cam, geo.transform_to(prev_cam, raw.pos[0].double().numpy()))).to(dt)
    return replace(raw, cam=torch.from_numpy(geo.pose_compose(last_cam, step))[None].to(dt),
                   cam_cov=G @ raw.cam_cov @ G.T, pos=pos, pos_cov=R @ raw.pos_cov @ R.T,
                   vel=(R @ raw.vel[..., None])[..., 0])


def hold(rec: FrameRecord, last: FrameRecord, window, cfg: SmootherConfig) -> WindowSmoother:
    """The network failed on frame ``rec.t``: the frame keeps the last estimate ``last``
    (camera and positions of t - 1), their covariances grown by this frame's step of the
    drift ramp (:func:`~hybrid_vb.records.drift_variance` of ``cfg``, clocked by
    ``rec.ego_std_sum``; the yaw's by :func:`~hybrid_vb.records.yaw_drift_variance`), and a
    fresh window starts there (``window`` as in :func:`restart`),
    anchored on the graph's own part of those covariances (without the drift term, which
    every later frame adds again). Returns the new window."""
    target = max(drift_variance(cfg, rec.t, rec.ego_std_sum), last.drift_var)
    target_yaw = max(yaw_drift_variance(cfg, rec.yaw_std_sum), last.yaw_drift_var)
    rec.clear()
    cam, cam_cov = last.camera.copy(), sym(last.camera_cov)
    d = last.drift_var  # the drift term inside the last covariances
    dy = last.yaw_drift_var  # ... and the yaw's
    if not (np.isfinite(cam).all() and is_spd(cam_cov, semi=True)):
        cam = cam if np.isfinite(cam).all() else np.zeros(3)
        cam_cov, d, dy = np.eye(3), 0.0, 0.0
    if dy > 0 and not is_spd(cam_cov - dy * np.diag([0.0, 0.0, 1.0]), semi=True):
        dy = 0.0
    good = {n: last.positions[n].copy() for n in sorted(last.positions)
            if np.isfinite(last.positions[n]).all() and is_spd(last.positions_cov[n])}
    cov = {n: sym(last.positions_cov[n]) for n in good}
    if d > 0 and not (is_spd(cam_cov[:2, :2] - d * np.eye(2), semi=True)
                      and all(is_spd(c - d * np.eye(2)) for c in cov.values())):
        d = 0.0  # not the drift the record says it holds: anchor on what it holds
    def shifted(c, v, v_yaw=0.0):  # a covariance with v m^2 more on x and y, v_yaw on the yaw
        out = c.copy()
        out[:2, :2] += v * np.eye(2)
        if v_yaw:
            out[2, 2] += v_yaw
        return out

    rec.record(cam, shifted(cam_cov, target - d, target_yaw - dy), good,
               {n: shifted(c, target - d) for n, c in cov.items()})
    rec.drift_var = target
    rec.yaw_drift_var = target_yaw
    return window(rec.t, cam, shifted(cam_cov, -d, -dy), good,
                  {n: shifted(c, -d) for n, c in cov.items()})[0]


def fresh_window(cfg: SmootherConfig, camera, t: int, cam, cam_cov, pos: dict,
                 cov: dict) -> tuple[WindowSmoother, dict]:
    """A new window whose first frame t is anchored by priors on ``cam`` (3,) and ``pos``
    (track -> (2,)) with their covariances; where that cannot be built, one holding the pose
    alone. Returns the window and the tracks it holds.

    The priors are independent: one on the pose (world axes) and one per track, so whatever
    correlation the estimate anchored on held between the camera and the tracks (in a running
    window, most of a track's world uncertainty is the camera's) is dropped. The world
    covariances of frame t stay those given, but the tracks' covariances relative to the
    camera come out wider than the old window's: conservative, and the widening carries into
    the next frames' reads and, with ``feedback="refined"``, into the network's input state
    (``python scripts/restart_rel_cov.py`` on students_noisy at frame 9: 5.7x the relative
    std, median over 27 tracks, 16.2x at most)."""
    try:
        sm = WindowSmoother(cfg, camera.intrinsics, camera.camera_height, camera.image_size[1])
        sm.add_frame(t, cam, pos, {}, {}, None, cam_prior_cov=cam_cov + 1e-6 * np.eye(3))
        for n, p in pos.items():
            sm.add_point_prior(t, n, p, cov[n] + 1e-6 * np.eye(2))
    except Exception:
        pos = {}
        sm = WindowSmoother(cfg, camera.intrinsics, camera.camera_height, camera.image_size[1])
        sm.add_frame(t, cam, {}, {}, {}, None, cam_prior_cov=np.eye(3))
    try:
        sm.optimize()
    except Exception:
        pass
    return sm, pos


def sanitized(raw: State, cam, cam_cov, pos: dict, cov: dict) -> State:
    """``raw`` with its camera replaced and anything non-finite dropped from the state."""
    has = raw.has_state.clone()
    P, C = raw.pos.clone(), raw.pos_cov.clone()
    has[0] = False
    for n, p in pos.items():
        has[0, n] = True
        P[0, n] = torch.from_numpy(p)
        C[0, n] = torch.from_numpy(cov[n])
    ego_ok = bool(torch.isfinite(raw.prev_ego).all())
    vel_ok = torch.isfinite(raw.vel).all(-1)
    dt = raw.cam.dtype
    return State(cam=torch.from_numpy(cam)[None].to(dt),
                 cam_cov=torch.from_numpy(cam_cov)[None].to(dt),
                 prev_ego=raw.prev_ego if ego_ok else torch.zeros_like(raw.prev_ego),
                 has_prev_ego=raw.has_prev_ego & ego_ok, pos=P, pos_cov=C,
                 vel=torch.where(vel_ok[..., None], raw.vel, torch.zeros_like(raw.vel)),
                 has_state=has, has_vel=raw.has_vel & has & vel_ok, last_obs=raw.last_obs,
                 pos_std=torch.nan_to_num(raw.pos_std, nan=0.5),
                 vel_std=torch.nan_to_num(raw.vel_std, nan=0.5),
                 ego_std=torch.nan_to_num(raw.ego_std, nan=0.5))
