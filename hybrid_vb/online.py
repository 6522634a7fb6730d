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

import numpy as np
import torch

from . import geometry as geo
from .cut_boxes import TrackAspects, whole_boxes
from .fallback import check_estimate, fresh_window, hold, reanchored, restart
from .model.rollout import State
from .model.stream_engine import StreamEngine
from .online_slots import SlotsMixin
from .online_steps import (  # noqa: F401 (re-exported)
    batch_reads,
    initial_step,
    network_alone,
    prediction,
    state_from,
    window_reads,
)
from .records import (
    DriftClock,
    FrameRecord,
    SmoothedRead,
    add_drift,
    odometry_yaw_step,
    tick_record,
)
from .smoother import SmootherConfig, SmootherFailure, WindowSmoother
from .smoother_odometry import with_position_ramp_of
from .track_heights import Camera, TrackHeights  # noqa: F401 (re-exported)
from .track_slots import TrackSlots


class OnlineCore(SlotsMixin):
    """The online estimator of one sequence, stepped one keyframe at a time.

    ``model``: a ViewBirdiformer; ``camera``: a :class:`Camera` (or a sequence); ``cfg``: the
    smoother's config (with ``full_odometry`` the caller gives full odometry readings and
    :meth:`SmootherConfig.with_full_odometry` is applied; with ``cfg.odometry_ramp_ref`` set
    the odometry's drift ramps follow the readings' stated sigma: :meth:`_scale_ramp`).
    ``refine=False``: the network alone. ``smoothed``: which
    fixed-lag reads each record carries — ``"off"``, ``"values"`` or ``"covariances"`` (one
    more marginal per frame) — or ``"batch"``: none, but every frame
    also goes into one graph of the whole sequence (:class:`hybrid_vb.batch.BatchGraph`),
    solved by :meth:`finish`, whose reads replace the fixed-lag ones (``batch_speed_prior``:
    with the batch's absolute-motion prior, :data:`hybrid_vb.batch.BATCH_SPEED_PRIOR`).
    ``on_prediction(t, Prediction)`` sees each of the network's predictions (over the slots).
    ``guide(t, State) -> State`` (refine on; for probes): replaces the network's input state
    after each frame t (e.g. ``scripts/state_guides.py``: the camera's motion known).

    Tracks have keys, slots and nodes (:class:`~hybrid_vb.track_slots.TrackSlots`, held as
    :attr:`tracks`); the slot methods are :class:`~hybrid_vb.online_slots.SlotsMixin`'s."""

    def __init__(self, model, camera, cfg: SmootherConfig, refine: bool = True,
                 smoothed: str = "off", full_odometry: bool = False, on_prediction=None,
                 batch_speed_prior: bool = True, guide=None):
        if smoothed not in ("off", "values", "covariances", "batch"):
            raise ValueError(f"smoothed must be 'off', 'values', 'covariances' or 'batch', got "
                             f"{smoothed!r}")
        self.camera = camera
        self.cfg = cfg.with_full_odometry() if full_odometry else cfg
        # the odometry's position ramp waits for the first full reading's sigma (_scale_ramp)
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
        self.aspects = TrackAspects(camera)  # by node: the shape of a box cut at the bottom
        self.tracks = TrackSlots()
        self._retired_rows: dict[int, np.ndarray] = {}  # key -> packed state (retire_dead)
        self.t = 0  # the next step's frame
        self.st: State | None = None  # the network's input state for the next step
        self.sm: WindowSmoother | None = None
        self.last: FrameRecord | None = None
        # the drift ramp's clock, kept for the frames a read can still ask for (all with a batch)
        self.clock = DriftClock(None if self._want_batch else 2 * self.cfg.window + 2)

    # ------------------------------------------------------------------ steps
    def step(self, boxes: dict[int, np.ndarray], odometry=None,
             net_boxes: dict[int, np.ndarray] | None = None,
             cut: set[int] | None = None) -> FrameRecord:
        """Estimate the next keyframe from its boxes (slot -> ``[u_min, v_min, u_max,
        v_max]``, finite, pixels) and ``odometry = (reading (3,), sigma (3,))`` of the step
        since the last keyframe (or None). ``net_boxes``: other boxes for the network (a
        model trained on smoothed box tracks), by default ``boxes``. ``cut``: the slots whose
        box the image's bottom border cut, judged before the boxes were undistorted or
        levelled (None: each box against the image height); with ``cfg.extend_cut`` such a
        box is made whole (:meth:`~hybrid_vb.cut_boxes.TrackAspects.whole`) for the network
        and the factors. Returns the frame's record (slot-keyed; also kept as
        :attr:`last`)."""
        t = self.t
        rec = FrameRecord(t)
        if (self._ramp_pending and odometry is not None
                and np.isfinite(np.asarray(odometry[0], dtype=np.float64)).all()):
            self._scale_ramp(odometry[1])
        # the network alone runs in inference mode, as Engine.rollout; the hybrid's state is
        # edited in place by the fallbacks, so there only the network's forward is
        with torch.inference_mode(not self.refine):
            self._grow()
            if self.cfg.extend_cut:
                boxes, cut = whole_boxes(self.aspects, self.tracks.node, boxes, cut,
                                         self.camera.image_size[1])
            self.net.set_frame(t, boxes if net_boxes is None else net_boxes)
            if not self.refine:
                self.st = network_alone(self.net, self.st, rec, self.last, self.clock,
                                        self.on_prediction)
            else:
                cut = None if cut is None else {self.tracks.node[n] for n in cut}
                if t == 0:
                    self._first(rec, self.tracks.by_node(boxes), cut)
                else:
                    self._next(rec, self.tracks.by_node(boxes), odometry, cut)
            if self.guide is not None and self.refine and self.st is not None:
                self.st = self.guide(t, self.st)
        self.t += 1
        self.last = rec
        return rec

    def _scale_ramp(self, sigma) -> None:
        """Scale the odometry's position ramp by the first full reading's stated ``sigma``
        (:func:`~hybrid_vb.smoother_odometry.with_position_ramp_of`); the window, made at
        frame 0, reads the same config. Frame 0's ramp is 0, so every frame gets the scaled
        one; later readings' sigmas do not change it (the yaw's ramp follows each step's)."""
        self._ramp_pending = False
        self.cfg = with_position_ramp_of(self.cfg, sigma)
        if self.sm is not None:
            self.sm.cfg = self.cfg

    def finish(self) -> list[SmoothedRead]:
        """The fixed-lag reads of every frame still in the window (the end of a sequence), or
        with ``smoothed="batch"`` the batch solve's reads of every frame (none when it failed:
        :attr:`batch_failed` says why)."""
        if self.batch is not None:
            return batch_reads(self.batch, self.cfg, self.tracks, self.clock)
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

    def _first(self, rec: FrameRecord, boxes: dict, cut: set | None) -> None:
        """Frame 0 (``boxes`` and ``cut``, as :meth:`step`'s, by node): the back-projection,
        refined."""
        tick_record(rec, self.clock)
        st = self.net.initial_state()
        h = self.heights
        for m, b in boxes.items():
            h.observe(m, b, None if cut is None else m in cut)
        sm = WindowSmoother(self.cfg, self.camera.intrinsics, self.camera.camera_height,
                            self.camera.image_size[1])
        pos0 = {m: st.pos[0, self.slot_of[m]].double().numpy() for m in boxes}
        t0 = time.perf_counter()
        args = (0, np.zeros(3), pos0, boxes, {m: h.half(m) for m in boxes}, None)
        kw = dict(cam_prior_cov=np.zeros((3, 3)),
                  half_height_std={m: h.half_std(m) for m in boxes}, cut=cut)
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

    def _next(self, rec: FrameRecord, boxes: dict, odometry, cut: set | None) -> None:
        """Frame t >= 1 (``boxes`` and ``cut``, as :meth:`step`'s, by node)."""
        t, sm, st, N = rec.t, self.sm, self.st, self.net.N
        tn = time.perf_counter()
        try:
            out = self.net.predict(t, st)
            raw = self.net.update(t, st, out)
            pred = prediction(out, N)
        except Exception:  # the network failed: frame t holds the last estimate
            tick_record(rec, self.clock)
            rec.refine_failed = True
            rec.smoothed += self._reads(sm, sm.frames())
            self.sm = hold(rec, self.last, self._window, self.cfg)
            if self.batch is not None:
                self.batch.fail(f"frame {t}: the network failed (no prediction)")
            return
        rec.network_ms = 1e3 * (time.perf_counter() - tn)
        # a step with a yaw reading counts the odometry's yaw step on the yaw's clock
        tick_record(rec, self.clock, pred.ego_cov, odometry_yaw_step(self.cfg, odometry))
        if self.on_prediction is not None:
            self.on_prediction(t, pred)
        t1 = time.perf_counter()
        h = self.heights
        for m, b in boxes.items():
            h.observe(m, b, None if cut is None else m in cut)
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
            kw = dict(half_height_std={m: h.half_std(m) for m in boxes}, odometry=odometry,
                      cut=cut)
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
