"""The parts of an online step that hold no state of their own (:mod:`hybrid_vb.online`):
the network's outputs as a numpy :class:`~hybrid_vb.smoother.Prediction`, the step that
initialises a camera, the network-alone step, the window's and the batch's reads, and the
state fed back to the network."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import torch

from . import geometry as geo
from .model.rollout import State, cov_std
from .model.stream_engine import StreamEngine
from .records import DriftClock, FrameRecord, SmoothedRead, tick_record
from .smoother import Prediction, WindowSmoother
from .track_slots import TrackSlots


def prediction(out: dict, N: int) -> Prediction:
    """The network's outputs of one frame (B = 1) as a numpy :class:`Prediction` over N
    slots."""
    g = {k: out[k][0].double().numpy() for k in ("ego", "ego_cov")}
    t = {k: out[k][0, :N].double().numpy() for k in ("pos", "pos_cov", "vel", "vel_cov")}
    return Prediction(active=out["active"][0, :N].numpy(), **g, **t)


def initial_step(ego: np.ndarray, odometry) -> np.ndarray:
    """The step that initialises camera t: the odometry's full reading, else the network's
    ego-motion (its yaw replaced by a gyroscope's reading)."""
    if odometry is None:
        return ego
    r = odometry[0]
    if np.isfinite(r).all():
        return r
    if np.isfinite(r[2]):
        return np.r_[ego[:2], r[2]]
    return ego


def network_alone(net: StreamEngine, st: State | None, rec: FrameRecord,
                  last: FrameRecord | None, clock: DriftClock, on_prediction=None) -> State:
    """Refine off, frame ``rec.t``: the network's own state ``st`` (of t - 1; None at frame 0)
    fed back, the estimate recorded in ``rec`` with its drift clock ticked; on a network error
    the last estimate ``last`` held (flagged). Returns the state for the next step."""
    t = rec.t
    t0 = time.perf_counter()
    if t == 0:
        tick_record(rec, clock)
        st = net.initial_state()
    else:
        try:
            out = net.predict(t, st)
            new = net.update(t, st, out)
        except Exception:  # the network failed: frame t holds the last estimate
            tick_record(rec, clock)
            rec.refine_failed = True
            rec.record(last.camera, last.camera_cov, last.positions, last.positions_cov)
            return st
        pred = prediction(out, net.N)
        tick_record(rec, clock, pred.ego_cov)
        if on_prediction is not None:
            on_prediction(t, pred)
        st = new
    est = (st.has_state[0] | net.frame(t)[1][0]).numpy()
    pos = {int(n): st.pos[0, n].double().numpy() for n in np.flatnonzero(est)}
    cov = {n: st.pos_cov[0, n].double().numpy() for n in pos}
    rec.record(st.cam[0].double().numpy(), st.cam_cov[0].double().numpy(), pos, cov)
    rec.network_ms = 1e3 * (time.perf_counter() - t0)
    return st


def window_reads(sm: WindowSmoother, frames, tracks: TrackSlots, clock: DriftClock,
                 covariances: bool) -> list[SmoothedRead]:
    """The window's current values of ``frames`` (slot-keyed through ``tracks``; with
    ``covariances`` also their joint-marginal covariances, none where the marginal fails),
    each with its drift clock from ``clock``; a frame whose values cannot be read is left
    out."""
    out = []
    for f in frames:
        try:
            cam = sm.pose(f)
            pos = {tracks.slot_of[m]: sm.point(f, m) for m in sm.tracks[f]}
        except Exception:  # a window left broken by a failure: nothing to read
            continue
        read = SmoothedRead(f, cam, pos, cfg=sm.cfg, ego_std_sum=clock.get(f),
                            yaw_std_sum=clock.yaw(f))
        if covariances:
            try:
                est = sm.estimate(f)
                read.camera_cov = est.cam_cov
                read.positions_cov = tracks.by_slot(est.pos_cov)
                read.rel_cov = tracks.by_slot(est.rel_cov)
            except Exception:
                pass
        out.append(read)
    return out


def state_from(est, sm: WindowSmoother, t: int, raw: State, slot_of: dict) -> State:
    """The network's next input state: the refined frame t (membership as the network's), or
    with ``feedback="network"`` the network's own updated state ``raw``. ``est`` is by node,
    the state by slot (``slot_of``: node -> slot)."""
    if sm.cfg.feedback == "network":
        return raw
    pos = raw.pos.clone()
    pos_cov = raw.pos_cov.clone()
    vel = raw.vel.clone()
    pos_std = raw.pos_std.clone()
    # motions go back to the network in its own terms: plus the drift velocity that its
    # predictions are modelled to carry (factors/drift.py), so that its frame stays consistent
    V = sm.drift_velocity(t)
    for m, p in est.pos.items():
        n = slot_of[m]
        pos[0, n] = torch.from_numpy(p)
        pos_cov[0, n] = torch.from_numpy(est.pos_cov[m])
        pos_std[0, n] = cov_std(torch.from_numpy(est.rel_cov[m]))
        if sm.has_node(t - 1, m):
            vel[0, n] = torch.from_numpy(p - sm.point(t - 1, m) + V)
    cam = torch.from_numpy(est.cam)[None].to(raw.cam.dtype)
    if (t - 1) in sm.tracks:
        moved = np.r_[est.cam[:2] + V, est.cam[2]]
        ego = torch.from_numpy(geo.pose_between(sm.pose(t - 1), moved))[None]
    else:
        ego = raw.prev_ego
    return State(cam=cam, cam_cov=torch.from_numpy(est.cam_cov)[None].to(raw.cam.dtype),
                 prev_ego=ego.to(raw.cam.dtype), has_prev_ego=raw.has_prev_ego | (t > 0),
                 pos=pos, pos_cov=pos_cov, vel=vel, has_state=raw.has_state,
                 has_vel=raw.has_vel, last_obs=raw.last_obs, pos_std=pos_std,
                 vel_std=raw.vel_std, ego_std=raw.ego_std)


def batch_reads(batch, cfg, tracks: TrackSlots, clock: DriftClock) -> list[SmoothedRead]:
    """The reads of every frame from the solve of ``batch`` (a :class:`~hybrid_vb.batch.
    BatchGraph`; slot-keyed through ``tracks``, each with its drift clock from ``clock`` and
    ``cfg``'s ramps), none when the solve fails. A graph that holds the drift itself
    (``batch.drift_in_graph``) gets no ramp on top."""
    try:
        sol = batch.solve()
    except Exception:
        return []
    slot = tracks.by_slot
    cfg = replace(cfg, drift_sigma=None) if batch.drift_in_graph else cfg
    return [SmoothedRead(t, e.cam, slot(e.pos), e.cam_cov, slot(e.pos_cov), cfg=cfg,
                         ego_std_sum=clock.get(t), rel_cov=slot(e.rel_cov),
                         yaw_std_sum=clock.yaw(t), unseen_var=slot(e.unseen_var))
            for t, e in sol]
