"""The online hybrid estimator, one network step at a time: the stateful core of every rollout.

:class:`OnlineCore` holds what the online estimator knows after each step: the network's
state (:class:`~hybrid_vb.model.stream_engine.StreamEngine`), the per-track heights
(:class:`TrackHeights`), the sliding window (:class:`~hybrid_vb.smoother.WindowSmoother`) and
the last step's estimate. :meth:`OnlineCore.step` takes one keyframe's boxes (and odometry)
and returns that frame's :class:`FrameRecord`; ``hybrid.run_rollout`` (a whole sequence) and
``stream.OnlineEstimator`` (a live stream) are loops over it, so both give the same numbers.

Per step (refine on): the network predicts frame t from the state of t - 1, the prediction
initialises frame t's nodes, the window is optimised, frame t is read out with its marginal
covariances (plus the drift term), and the refined frame becomes the network's next input
state. No exception from the network, the smoother or GTSAM ends a run: the frame keeps the
network's estimate (:mod:`hybrid_vb.fallback`) and ``refine_failed`` is set.
``KeyboardInterrupt`` is never caught. With ``refine=False`` the core is the network alone
(its own state fed back, covariances propagated to first order).

A track has a *key* (the caller's id), a *slot* (its column in the network's state, given out
by :meth:`OnlineCore.slot` in order of first appearance, or reserved up front with
:meth:`OnlineCore.reserve`) and a *node* (its number in the window's graph, the key itself
where it can be). The network reads the active tracks in ascending key order and the window
adds nodes and factors in node order, so results depend on the keys alone: not on the order
tracks appeared in, nor on how many slots exist.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, replace

import numpy as np
import torch

from . import geometry as geo
from .fallback import check_estimate, fresh_window, hold, reanchored, restart
from .model.rollout import State, cov_std
from .model.stream_engine import StreamEngine, grow_state
from .records import (
    DriftClock,
    FrameRecord,
    SmoothedRead,
    add_drift,
    odometry_yaw_step,
    tick_record,
)
from .smoother import Prediction, SmootherConfig, SmootherFailure, WindowSmoother, clipped_bottom
from .track_slots import TrackSlots

HEIGHT_BOUNDS = (1.2, 2.2)  # m, plausible pedestrian heights
MIN_FOOT_ROW = 2.0  # px below the horizon for a usable height estimate
HEIGHT_PRIOR_STD = 0.07  # m, spread of true heights around the assumed one (no box yet)
HEIGHT_FLOOR_STD = 0.02  # m, what the boxes can never pin down better
MAX_HEIGHT_SAMPLES = 500  # boxes per track the height median keeps (200 s of a 0.4 s step)


@dataclass(frozen=True)
class Camera:
    """The camera of a run: ``intrinsics`` (3, 3) px, ``image_size`` ``[width, height]`` px,
    ``camera_height`` and ``pedestrian_height`` (m); a :class:`~hybrid_vb.sequence.Sequence`
    has the same attributes."""

    intrinsics: np.ndarray
    image_size: np.ndarray
    camera_height: float
    pedestrian_height: float


class TrackHeights:
    """Online per-track height (m) from box extents: ``h = camera_height * (v_max - v_min) /
    (v_max - cy)`` (the feet are on the ground), median over the track's last
    :data:`MAX_HEIGHT_SAMPLES` usable boxes (a foot below the horizon, a bottom edge not on the
    image's border; all of them in any ETH/UCY-length sequence; the
    cap bounds a live stream's memory), clamped; the assumed height until a usable box is
    seen. ``camera``: a :class:`Camera` or a sequence."""

    def __init__(self, camera):
        self.cam_h = camera.camera_height
        self.cy = camera.intrinsics[1, 2]
        self.rows = float(camera.image_size[1])
        self.default = camera.pedestrian_height
        self.samples: dict[int, deque[float]] = {}

    def observe(self, n: int, box: np.ndarray) -> None:
        below = box[3] - self.cy
        # a bottom edge on the image's border may be the border's (smoother.clipped_bottom)
        if below > MIN_FOOT_ROW and not clipped_bottom(box, self.rows):
            h = self.cam_h * (box[3] - box[1]) / below
            s = self.samples.get(n)
            if s is None:
                s = self.samples[n] = deque(maxlen=MAX_HEIGHT_SAMPLES)
            s.append(float(np.clip(h, *HEIGHT_BOUNDS)))

    def half(self, n: int) -> float:
        s = self.samples.get(n)
        return 0.5 * (float(np.median(s)) if s else self.default)

    def half_std(self, n: int) -> float:
        """Standard deviation (m) of :meth:`half`: the spread of the track's height samples
        over their square-root count (floored), the population spread before three samples."""
        s = self.samples.get(n, [])
        if len(s) < 3:
            return 0.5 * HEIGHT_PRIOR_STD
        return 0.5 * max(HEIGHT_FLOOR_STD, float(np.std(s)) / np.sqrt(len(s)))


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


class OnlineCore:
    """The online estimator of one sequence, stepped one keyframe at a time.

    ``model``: a ViewBirdiformer; ``camera``: a :class:`Camera` (or a sequence); ``cfg``: the
    smoother's config (with ``full_odometry``, :meth:`SmootherConfig.with_full_odometry` is
    applied: the caller will give full odometry readings; with ``cfg.odometry_ramp_ref`` set
    the odometry's drift ramps scale with the readings' stated sigma, the position's by the
    first full reading's, the yaw's by each step's: :meth:`SmootherConfig.
    odometry_ramp_ratio`). ``refine=False``: the network alone. ``smoothed``: which
    fixed-lag reads each record carries — ``"off"``, ``"values"`` or ``"covariances"`` (one
    more marginal per frame) — or ``"batch"``: none, but every frame
    also goes into one graph of the whole sequence (:class:`hybrid_vb.batch.BatchGraph`),
    solved by :meth:`finish`, whose reads replace the fixed-lag ones (``batch_speed_prior``:
    with the batch's absolute-motion prior, :data:`hybrid_vb.batch.BATCH_SPEED_PRIOR`).
    ``on_prediction(t, Prediction)`` sees each of the network's predictions (over the slots).
    ``guide(t, State) -> State`` (refine on; for probes): replaces the network's input state
    after each frame t (e.g. ``scripts/state_guides.py``: the camera's motion known).

    Tracks have keys, slots and nodes (:class:`~hybrid_vb.track_slots.TrackSlots`, held as
    :attr:`tracks`)."""

    def __init__(self, model, camera, cfg: SmootherConfig, refine: bool = True,
                 smoothed: str = "off", full_odometry: bool = False, on_prediction=None,
                 batch_speed_prior: bool = True, guide=None):
        if smoothed not in ("off", "values", "covariances", "batch"):
            raise ValueError(f"smoothed must be 'off', 'values', 'covariances' or 'batch', got "
                             f"{smoothed!r}")
        self.camera = camera
        self.cfg = cfg.with_full_odometry() if full_odometry else cfg
        # the odometry's position ramp (with_full_odometry's drift_sigma) waits for the first
        # full reading's stated sigma to scale it (SmootherConfig.odometry_ramp_ratio; 1
        # without odometry_ramp_ref)
        self._ramp_pending = (full_odometry and cfg.drift_mode in ("covariance", "network")
                              and cfg.odometry_drift_sigma is not None)
        self.refine = refine
        self.batch = None  # the whole sequence's graph (smoothed="batch"), made at frame 0
        self._want_batch = smoothed == "batch" and refine
        self._batch_speed_prior = batch_speed_prior
        self.smoothed = "off" if smoothed == "batch" else smoothed
        self.on_prediction = on_prediction
        self.guide = guide
        self.net = StreamEngine(model, camera.intrinsics, camera.camera_height,
                                camera.pedestrian_height)
        self.heights = TrackHeights(camera)  # by node
        self.tracks = TrackSlots()
        self.t = 0  # the next step's frame
        self.st: State | None = None  # the network's input state for the next step
        self.sm: WindowSmoother | None = None
        self.last: FrameRecord | None = None
        # the drift ramp's clock, kept for the frames a read can still ask for (all with a batch)
        self.clock = DriftClock(None if self._want_batch else 2 * self.cfg.window + 2)

    # ------------------------------------------------------------------ slots and nodes
    def slot(self, key: int) -> int:
        """The slot of track ``key`` (an int), given out on first use."""
        return self.tracks.slot(key)

    def reserve(self, keys) -> None:
        """Give slots to ``keys`` now, in this order (a file's columns: slot = column)."""
        for k in keys:
            self.tracks.slot(int(k))

    @property
    def slot_of(self) -> dict[int, int]:
        """Node -> slot."""
        return self.tracks.slot_of

    def _grow(self) -> None:
        pending = self.tracks.take_pending()
        if not pending:
            return
        self.net.grow(pending)
        if self.st is not None:
            self.st = grow_state(self.st, self.net.blank(len(pending)))

    # ------------------------------------------------------------------ steps
    def step(self, boxes: dict[int, np.ndarray], odometry=None,
             net_boxes: dict[int, np.ndarray] | None = None) -> FrameRecord:
        """Estimate the next keyframe from its boxes (slot -> ``[u_min, v_min, u_max,
        v_max]``, finite, pixels) and ``odometry = (reading (3,), sigma (3,))`` of the step
        since the last keyframe (or None). ``net_boxes``: other boxes for the network (a
        model trained on smoothed box tracks), by default ``boxes``. Returns the frame's
        record (slot-keyed; also kept as :attr:`last`)."""
        t = self.t
        rec = FrameRecord(t)
        if (self._ramp_pending and odometry is not None
                and np.isfinite(np.asarray(odometry[0], dtype=np.float64)).all()):
            self._scale_ramp(odometry[1])
        # the network alone runs in inference mode, as Engine.rollout; the hybrid's state is
        # edited in place by the fallbacks, so there only the network's forward is
        with torch.inference_mode(not self.refine):
            self._grow()
            self.net.set_frame(t, boxes if net_boxes is None else net_boxes)
            if not self.refine:
                self.st = network_alone(self.net, self.st, rec, self.last, self.clock,
                                        self.on_prediction)
            elif t == 0:
                self._first(rec, self.tracks.by_node(boxes))
            else:
                self._next(rec, self.tracks.by_node(boxes), odometry)
            if self.guide is not None and self.refine and self.st is not None:
                self.st = self.guide(t, self.st)
        self.t += 1
        self.last = rec
        return rec

    def _scale_ramp(self, sigma) -> None:
        """Scale the odometry's position ramp (``drift_sigma`` = ``odometry_drift_sigma`` per
        step) by the first full reading's stated ``sigma`` (3,) over the one it was chosen at
        (:meth:`~hybrid_vb.smoother.SmootherConfig.odometry_ramp_ratio`); the window, made at
        frame 0, reads the same config. Frame 0's ramp is 0, so every frame gets the scaled
        one; later readings' sigmas do not change it (the yaw's ramp follows each step's)."""
        self._ramp_pending = False
        r = self.cfg.odometry_ramp_ratio(sigma)[0]
        if r == 1.0:
            return
        self.cfg = replace(self.cfg, drift_sigma=float(self.cfg.odometry_drift_sigma) * r)
        if self.sm is not None:
            self.sm.cfg = self.cfg

    def finish(self) -> list[SmoothedRead]:
        """The fixed-lag reads of every frame still in the window (the end of a sequence), or
        with ``smoothed="batch"`` the batch solve's reads of every frame (none when it failed:
        :attr:`batch_failed` says why)."""
        if self.batch is not None:
            try:
                sol = self.batch.solve()
            except Exception:
                return []
            slot = self.tracks.by_slot
            # covariances of the graph that holds the drift: no ramp is added on top
            cfg = replace(self.cfg, drift_sigma=None) if self.batch.drift_in_graph else self.cfg
            return [SmoothedRead(t, e.cam, slot(e.pos), e.cam_cov, slot(e.pos_cov), cfg=cfg,
                                 ego_std_sum=self.clock.get(t), rel_cov=slot(e.rel_cov),
                                 yaw_std_sum=self.clock.yaw(t))
                    for t, e in sol]
        return self._reads(self.sm, self.sm.frames()) if self.sm is not None else []

    @property
    def batch_failed(self) -> str | None:
        """Why the batch estimate was not made (None: made, or not asked for)."""
        if self._want_batch and self.batch is None:
            return "no frame reached the graph"
        return self.batch.failed if self.batch is not None else None

    @property
    def batch_unsettled(self) -> float | None:
        """The batch's :attr:`~hybrid_vb.batch.BatchGraph.unsettled` (None: settled, or none)."""
        return self.batch.unsettled if self.batch is not None else None

    def _clock(self, rec: FrameRecord, ego_cov=None, odometry=None) -> None:
        """Set ``rec.ego_std_sum`` and ``rec.yaw_std_sum`` (:class:`~hybrid_vb.records.
        DriftClock`; ``ego_cov``: this step's network ego-motion covariance, None where there
        is none; ``odometry``: its ``(reading, sigma)``: a step with a yaw reading counts
        :func:`~hybrid_vb.records.odometry_yaw_step` on the yaw's clock)."""
        tick_record(rec, self.clock, ego_cov, odometry_yaw_step(self.cfg, odometry))

    def _first(self, rec: FrameRecord, boxes: dict) -> None:
        """Frame 0 (``boxes`` by node): the back-projection, refined."""
        self._clock(rec)
        st = self.net.initial_state()
        h = self.heights
        for m, b in boxes.items():
            h.observe(m, b)
        sm = WindowSmoother(self.cfg, self.camera.intrinsics, self.camera.camera_height,
                            self.camera.image_size[1])
        pos0 = {m: st.pos[0, self.slot_of[m]].double().numpy() for m in boxes}
        t0 = time.perf_counter()
        args = (0, np.zeros(3), pos0, boxes, {m: h.half(m) for m in boxes}, None)
        kw = dict(cam_prior_cov=np.zeros((3, 3)),
                  half_height_std={m: h.half_std(m) for m in boxes})
        if self._want_batch:
            from .batch import BatchGraph

            self.batch = BatchGraph(self.cfg, self.camera.intrinsics, self.camera.camera_height,
                                    speed_prior=self._batch_speed_prior,
                                    image_height=self.camera.image_size[1])
            self.batch.add_frame(*args, **kw)
        try:
            sm.add_frame(*args, **kw)
            st = self._refine(rec, sm, st, st, t0)
        except Exception:  # the smoother or GTSAM: frame 0 keeps the back-projection
            rec.refine_failed = True
            sm, st = self._restart(rec, sm, st)
        self.sm, self.st = sm, st

    def _next(self, rec: FrameRecord, boxes: dict, odometry) -> None:
        """Frame t >= 1 (``boxes`` by node)."""
        t, sm, st, N = rec.t, self.sm, self.st, self.net.N
        tn = time.perf_counter()
        try:
            out = self.net.predict(t, st)
            raw = self.net.update(t, st, out)
            pred = prediction(out, N)
        except Exception:  # the network failed: frame t holds the last estimate
            self._clock(rec)
            rec.refine_failed = True
            rec.smoothed += self._reads(sm, sm.frames())
            self.sm = hold(rec, self.last, self._window, self.cfg)
            if self.batch is not None:
                self.batch.fail(f"frame {t}: the network failed (no prediction)")
            return
        rec.network_ms = 1e3 * (time.perf_counter() - tn)
        self._clock(rec, pred.ego_cov, odometry)
        if self.on_prediction is not None:
            self.on_prediction(t, pred)
        t1 = time.perf_counter()
        h = self.heights
        for m, b in boxes.items():
            h.observe(m, b)
        active = [int(n) for n in np.flatnonzero(pred.active)]
        cam_prev = sm.pose(t - 1)
        cam_init = geo.pose_compose(cam_prev, initial_step(pred.ego, odometry))
        pos_init = self.tracks.by_node({n: geo.transform_from(cam_prev, pred.pos[n])
                                        for n in active})
        try:
            if not (np.isfinite(cam_init).all() and all(np.isfinite(p).all()
                                                        for p in pos_init.values())):
                raise SmootherFailure("non-finite network prediction")
            args = (t, cam_init, pos_init, boxes, {m: h.half(m) for m in boxes},
                    self.tracks.node_prediction(pred, active))
            kw = dict(half_height_std={m: h.half_std(m) for m in boxes}, odometry=odometry)
            if self.batch is not None:
                self.batch.add_frame(*args, **kw)
            sm.add_frame(*args, **kw)
            st = self._refine(rec, sm, st, raw, t1)
        except Exception:  # the smoother or GTSAM (any error): the network's estimate,
            rec.refine_failed = True  # its step taken from the estimate of t - 1
            if self.last is not None:
                raw = reanchored(raw, self.st, self.last.camera,
                                 initial_step(pred.ego, odometry))
            sm, st = self._restart(rec, sm, raw)
        self.sm, self.st = sm, st

    def _restart(self, rec: FrameRecord, old: WindowSmoother, raw: State):
        rec.smoothed += self._reads(old, old.frames())
        return restart(rec, self.last, raw, self.net.N, self.cfg, self._window)

    def _window(self, t: int, cam, cam_cov, pos: dict, cov: dict):
        """A fresh window at frame t anchored on ``cam`` and ``pos`` (slot-keyed, with
        ``cov``): :func:`~hybrid_vb.fallback.fresh_window` over nodes. Returns the window and
        the tracks (slots) it holds."""
        sm, held = fresh_window(self.cfg, self.camera, t, cam, cam_cov, self.tracks.by_node(pos),
                                self.tracks.by_node(cov))
        return sm, self.tracks.by_slot(held)

    def _refine(self, rec: FrameRecord, sm: WindowSmoother, prev: State, raw: State,
                t_start: float) -> State:
        """Optimise, read frame t, upkeep the window; returns the refined state for the
        network. Raises (and keeps nothing) when the estimate of frame t is not finite with
        symmetric positive definite covariances."""
        t = rec.t
        sm.optimize()
        t_cov = time.perf_counter()
        est = sm.estimate(t)
        rec.covariance_ms = 1e3 * (time.perf_counter() - t_cov)
        check_estimate(est, first=t == 0)
        slot = self.tracks.by_slot
        rec.record(est.cam, est.cam_cov, slot(est.pos), slot(est.pos_cov))
        rec.rel_cov = slot(est.rel_cov)
        add_drift(rec, sm.cfg)
        sm.freeze(t)
        rec.smoothed += self._reads(sm, [f for f in sm.frames() if f <= t - sm.cfg.window])
        sm.marginalize_before(t - sm.cfg.window + 1)
        rec.smoother_ms = 1e3 * (time.perf_counter() - t_start) - rec.covariance_ms
        return state_from(est, sm, t, raw, self.slot_of)

    def _reads(self, sm: WindowSmoother, frames) -> list[SmoothedRead]:
        """:func:`window_reads` of ``frames`` with this run's kind of fixed-lag reads."""
        if self.smoothed == "off":
            return []
        return window_reads(sm, frames, self.tracks, self.clock,
                            self.smoothed == "covariances")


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
