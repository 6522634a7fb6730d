"""The hybrid estimator: the network proposes, the window smoother refines, and the refined
state of frame t is the network's t - 1 state at t + 1.

:func:`run_rollout` is the online estimator (reads no ground truth); :func:`run_one_step` the
paper's protocol (the state of t - 1 from ground truth, refined per frame with that state held
fixed). Both return the arrays of a FORMAT.md ``result.npz`` (see :func:`to_result`).

No exception from the network, the smoother or GTSAM on one frame ends a run: the frame keeps
the network's estimate (the prediction composed with the last state; where the network itself
fails, the last estimate held) and is flagged in ``refine_failed``; a fresh window starts there.
``KeyboardInterrupt`` is never caught. Every recorded covariance is symmetric positive
definite (the first camera's gauge excepted: positive semi-definite) or NaN with its estimate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from . import geometry as geo
from .model.rollout import Engine, State, cov_std, frame0_backprojection, one_step_predictions
from .sequence import Result, Sequence
from .smoother import Prediction, SmootherConfig, SmootherFailure, WindowSmoother

HEIGHT_BOUNDS = (1.2, 2.2)  # m, plausible pedestrian heights
MIN_FOOT_ROW = 2.0  # px below the horizon for a usable height estimate
HEIGHT_PRIOR_STD = 0.07  # m, spread of true heights around the assumed one (no box yet)
HEIGHT_FLOOR_STD = 0.02  # m, what the boxes can never pin down better


class TrackHeights:
    """Online per-track height (m) from box extents: ``h = camera_height * (v_max - v_min) /
    (v_max - cy)`` (the feet are on the ground), median over the boxes seen so far, clamped;
    the file's assumed height until a usable box is seen."""

    def __init__(self, seq: Sequence):
        self.cam_h = seq.camera_height
        self.cy = seq.intrinsics[1, 2]
        self.default = seq.pedestrian_height
        self.samples: dict[int, list[float]] = {}

    def observe(self, n: int, box: np.ndarray) -> None:
        below = box[3] - self.cy
        if below > MIN_FOOT_ROW:
            h = self.cam_h * (box[3] - box[1]) / below
            self.samples.setdefault(n, []).append(float(np.clip(h, *HEIGHT_BOUNDS)))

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


@dataclass
class Run:
    """Per-frame outputs of one run over a sequence (world = first camera frame)."""

    T: int
    N: int
    camera: np.ndarray = None
    camera_cov: np.ndarray = None
    positions: np.ndarray = None
    positions_cov: np.ndarray = None
    refine_failed: np.ndarray = None
    timing: dict = field(default_factory=dict)

    def __post_init__(self):
        T, N = self.T, self.N
        self.camera = np.full((T, 3), np.nan)
        self.camera_cov = np.full((T, 3, 3), np.nan)
        self.positions = np.full((T, N, 2), np.nan)
        self.positions_cov = np.full((T, N, 2, 2), np.nan)
        self.refine_failed = np.zeros(T, dtype=bool)
        self.timing = {k: np.zeros(T) for k in ("network_ms", "smoother_ms", "covariance_ms")}
        # fixed-lag smoothed values (frame t as it leaves the window); their covariances only
        # when the run was asked for them (``smoothed_cov``)
        self.smoothed_camera = np.full((T, 3), np.nan)
        self.smoothed_positions = np.full((T, N, 2), np.nan)
        self.smoothed_camera_cov = np.full((T, 3, 3), np.nan)
        self.smoothed_positions_cov = np.full((T, N, 2, 2), np.nan)
        self.has_smoothed_cov = False


def _prediction(out: dict, N: int) -> Prediction:
    g = {k: out[k][0].double().numpy() for k in ("ego", "ego_cov")}
    t = {k: out[k][0, :N].double().numpy() for k in ("pos", "pos_cov", "vel", "vel_cov")}
    return Prediction(active=out["active"][0, :N].numpy(), **g, **t)


def _boxes(seq: Sequence, t: int) -> dict[int, np.ndarray]:
    return {int(n): seq.boxes[t, n] for n in np.flatnonzero(seq.observed[t])}


def _record(run: Run, t: int, cam, cam_cov, pos: dict, pos_cov: dict) -> None:
    run.camera[t], run.camera_cov[t] = cam, cam_cov
    for n, p in pos.items():
        run.positions[t, n] = p
        run.positions_cov[t, n] = pos_cov[n]


def _record_smoothed(run: Run, sm: WindowSmoother, frames) -> None:
    """The window's current values of ``frames`` (and, with ``run.has_smoothed_cov``, their
    joint-marginal covariances plus the drift term; NaN where the marginal fails, and a
    frame whose values cannot be read keeps what it had)."""
    for f in frames:
        try:
            cam = sm.pose(f)
            pos = {n: sm.point(f, n) for n in sm.tracks[f]}
        except Exception:  # a window left broken by a failure: nothing to read
            continue
        run.smoothed_camera[f] = cam
        for n, p in pos.items():
            run.smoothed_positions[f, n] = p
        if not run.has_smoothed_cov:
            continue
        try:
            est = sm.estimate(f)
        except Exception:
            continue
        run.smoothed_camera_cov[f] = est.cam_cov
        for n, c in est.pos_cov.items():
            run.smoothed_positions_cov[f, n] = c
        add_drift_covariance(run, f, sm.cfg, smoothed=True)


def run_rollout(model, seq: Sequence, cfg: SmootherConfig, smooth_states: bool = False,
                progress=None, on_prediction=None, smoothed_cov: bool = False) -> Run:
    """Online hybrid estimate of ``seq`` (boxes only; no ``gt_*`` key is read).

    ``progress(t)`` is called after each frame; ``on_prediction(t, Prediction)`` with each of
    the network's predictions (calibration uses it). The fixed-lag smoothed values (each frame
    as it leaves the window, the last window's at the end) are always recorded; with
    ``smoothed_cov`` also their marginal covariances (one more marginal per frame)."""
    N = seq.N
    run = Run(seq.T, N)
    run.has_smoothed_cov = smoothed_cov
    odo = odometry_steps(seq)
    if odo is not None and np.isfinite(seq.odometry).all(1).any():
        # full readings hold the scale and the common velocity in the graph
        cfg = cfg.with_full_odometry()
    heights = TrackHeights(seq)
    eng = Engine(model, [seq], smooth_states)
    st = eng.initial_state()
    boxes = _boxes(seq, 0)
    for n, b in boxes.items():
        heights.observe(n, b)
    sm = WindowSmoother(cfg, seq.intrinsics, seq.camera_height)
    pos0 = {n: st.pos[0, n].double().numpy() for n in boxes}
    t0 = time.perf_counter()
    try:
        sm.add_frame(0, np.zeros(3), pos0, boxes, {n: heights.half(n) for n in boxes}, None,
                     cam_prior_cov=np.zeros((3, 3)),
                     half_height_std={n: heights.half_std(n) for n in boxes})
        st = _refine(run, sm, 0, st, st, seq, t0)
    except Exception:  # the smoother or GTSAM: frame 0 keeps the back-projection
        run.refine_failed[0] = True
        sm, st = _restart(run, sm, 0, st, seq, heights, cfg)
    for t in range(1, seq.T):
        tn = time.perf_counter()
        try:
            out = eng.predict(t, st)
            raw = eng.update(t, st, out)
            pred = _prediction(out, N)
        except Exception:  # the network failed: frame t holds the last estimate
            run.refine_failed[t] = True
            sm = _hold(run, sm, t, seq, cfg)
            if progress is not None:
                progress(t)
            continue
        run.timing["network_ms"][t] = 1e3 * (time.perf_counter() - tn)
        if on_prediction is not None:
            on_prediction(t, pred)
        t1 = time.perf_counter()
        boxes = _boxes(seq, t)
        for n, b in boxes.items():
            heights.observe(n, b)
        active = [int(n) for n in np.flatnonzero(pred.active)]
        cam_prev = sm.pose(t - 1)
        cam_init = geo.pose_compose(cam_prev, _initial_step(pred.ego, odo, t))
        pos_init = {n: geo.transform_from(cam_prev, pred.pos[n]) for n in active}
        try:
            if not (np.isfinite(cam_init).all() and all(np.isfinite(p).all()
                                                        for p in pos_init.values())):
                raise SmootherFailure("non-finite network prediction")
            sm.add_frame(t, cam_init, pos_init, boxes, {n: heights.half(n) for n in boxes},
                         pred, half_height_std={n: heights.half_std(n) for n in boxes},
                         odometry=None if odo is None else odo[t])
            st = _refine(run, sm, t, st, raw, seq, t1)
        except Exception:  # the smoother or GTSAM (any error): the network's estimate
            run.refine_failed[t] = True
            sm, st = _restart(run, sm, t, raw, seq, heights, cfg)
        if progress is not None:
            progress(t)
    _record_smoothed(run, sm, sm.frames())
    _fill_smoothed(run)
    return run


def _fill_smoothed(run: Run) -> None:
    """Where the window left no fixed-lag value (a frame lost to a failure) or no marginal
    covariance, the online one stands in: a smoothed estimate is never less certain than the
    online one, so its covariance is the conservative choice."""
    gone = ~np.isfinite(run.smoothed_camera).all(-1)
    run.smoothed_camera[gone] = run.camera[gone]
    lost = ~np.isfinite(run.smoothed_positions).all(-1)
    run.smoothed_positions[lost] = run.positions[lost]
    if not run.has_smoothed_cov:
        return
    no_cov = ~np.isfinite(run.smoothed_camera_cov).all((-1, -2))
    run.smoothed_camera_cov[no_cov] = run.camera_cov[no_cov]
    no_cov = ~np.isfinite(run.smoothed_positions_cov).all((-1, -2))
    run.smoothed_positions_cov[no_cov] = run.positions_cov[no_cov]


def odometry_steps(seq: Sequence) -> dict[int, tuple[np.ndarray, np.ndarray]] | None:
    """Frame t -> ``(reading of the step t - 1 -> t (3,), sigma (3,))`` of the sequence's
    odometry (FORMAT.md), None without one."""
    if seq.odometry is None:
        return None
    return {t: (seq.odometry[t - 1], seq.odometry_sigma) for t in range(1, seq.T)}


def _initial_step(ego: np.ndarray, odo, t: int) -> np.ndarray:
    """The step that initialises camera t: the odometry's full reading, else the network's
    ego-motion (its yaw replaced by a gyroscope's reading)."""
    if odo is None:
        return ego
    r = odo[t][0]
    if np.isfinite(r).all():
        return r
    if np.isfinite(r[2]):
        return np.r_[ego[:2], r[2]]
    return ego


def _refine(run: Run, sm: WindowSmoother, t: int, prev: State, raw: State, seq: Sequence,
            t_start: float) -> State:
    """Optimise, read frame t, upkeep the window; returns the refined state for the network.
    Raises (and records nothing) when the estimate of frame t is not finite with symmetric
    positive definite covariances."""
    sm.optimize()
    t_cov = time.perf_counter()
    est = sm.estimate(t)
    run.timing["covariance_ms"][t] = 1e3 * (time.perf_counter() - t_cov)
    _check_estimate(est, first=t == 0)
    _record(run, t, est.cam, est.cam_cov, est.pos, est.pos_cov)
    add_drift_covariance(run, t, sm.cfg)
    sm.freeze(t)
    leaving = [f for f in sm.frames() if f <= t - sm.cfg.window]
    _record_smoothed(run, sm, leaving)
    sm.marginalize_before(t - sm.cfg.window + 1)
    run.timing["smoother_ms"][t] = 1e3 * (time.perf_counter() - t_start) \
        - run.timing["covariance_ms"][t]
    return _state_from(est, sm, t, raw)


def drift_variance(cfg: SmootherConfig, t: int) -> float:
    """``(t sigma)^2``: the variance (m^2, per axis) that an unobservable common velocity of
    std ``cfg.drift_sigma`` (m per step) adds to every world position of frame t."""
    if cfg.drift_sigma is None or cfg.drift_mode != "covariance":
        return 0.0
    return float((t * cfg.drift_sigma) ** 2)


def add_drift_covariance(run: Run, t: int, cfg: SmootherConfig, smoothed: bool = False) -> None:
    """Add the drift variance to the recorded world-frame covariances of frame t (the online
    ones, or with ``smoothed`` the fixed-lag ones): camera and every track shift together, so
    each position covariance grows by ``(t sigma)^2 I``."""
    d = drift_variance(cfg, t)
    if d == 0.0:
        return
    cam_cov = run.smoothed_camera_cov if smoothed else run.camera_cov
    pos_cov = run.smoothed_positions_cov if smoothed else run.positions_cov
    cam_cov[t, :2, :2] += d * np.eye(2)
    ok = np.isfinite(pos_cov[t, :, 0, 0])
    pos_cov[t, ok] += d * np.eye(2)


def _state_from(est, sm: WindowSmoother, t: int, raw: State) -> State:
    """The network's next input state: the refined frame t (membership as the network's), or
    with ``feedback="network"`` the network's own updated state ``raw``."""
    if sm.cfg.feedback == "network":
        return raw
    pos = raw.pos.clone()
    pos_cov = raw.pos_cov.clone()
    vel = raw.vel.clone()
    pos_std = raw.pos_std.clone()
    # motions go back to the network in its own terms: plus the drift velocity that its
    # predictions are modelled to carry (factors/drift.py), so that its frame stays consistent
    V = sm.drift_velocity(t)
    for n, p in est.pos.items():
        pos[0, n] = torch.from_numpy(p)
        pos_cov[0, n] = torch.from_numpy(est.pos_cov[n])
        pos_std[0, n] = cov_std(torch.from_numpy(est.rel_cov[n]))
        if sm.has_node(t - 1, n):
            vel[0, n] = torch.from_numpy(p - sm.point(t - 1, n) + V)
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


def _check_estimate(est, first: bool = False) -> None:
    """Raise :class:`SmootherFailure` unless ``est`` (an :class:`~hybrid_vb.smoother.Estimate`)
    is finite with symmetric positive definite covariances (the first camera's, the gauge,
    positive semi-definite). Symmetrises the covariances in place."""
    est.cam_cov = _sym(est.cam_cov)
    if not (np.isfinite(est.cam).all() and _is_spd(est.cam_cov, semi=first)):
        raise SmootherFailure("camera estimate not finite or its covariance not positive "
                              "definite")
    for n in est.pos:
        est.pos_cov[n] = _sym(est.pos_cov[n])
        if not (np.isfinite(est.pos[n]).all() and _is_spd(est.pos_cov[n])):
            raise SmootherFailure(f"track {n}: position not finite or its covariance not "
                                  "positive definite")


def _sym(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64)
    return 0.5 * (c + np.swapaxes(c, -1, -2))


def _is_spd(c: np.ndarray, semi: bool = False) -> bool:
    """``c`` (k, k) is finite, symmetric and positive definite (``semi``: semi-definite, to
    rounding)."""
    c = np.asarray(c, dtype=np.float64)
    if not np.isfinite(c).all():
        return False
    scale = max(float(np.abs(c).max()), 1e-300)
    if np.abs(c - c.T).max() > 1e-9 * scale:
        return False
    w = np.linalg.eigvalsh(c)
    return bool(w.min() >= -1e-12 * scale if semi else w.min() > 0)


def _clear(run: Run, t: int) -> None:
    """Forget what a failed attempt recorded for frame t."""
    run.camera[t], run.camera_cov[t] = np.nan, np.nan
    run.positions[t], run.positions_cov[t] = np.nan, np.nan


def _restart(run: Run, old: WindowSmoother, t: int, raw: State, seq: Sequence,
             heights: TrackHeights, cfg: SmootherConfig):
    """Frame t keeps the network's estimate ``raw`` (the last recorded pose where the network
    gave nothing finite; only tracks with a finite position and a positive definite
    covariance); a fresh window starts there, anchored by priors on that estimate. Where even
    that window cannot be built, a bare one holds the pose alone."""
    _record_smoothed(run, old, old.frames())
    _clear(run, t)
    cam = raw.cam[0].double().numpy()
    cam_cov = _sym(raw.cam_cov[0].double().numpy())
    if not (np.isfinite(cam).all() and _is_spd(cam_cov, semi=True)):
        prev = run.camera[t - 1] if t > 0 else np.zeros(3)
        cam = prev if np.isfinite(prev).all() else np.zeros(3)
        cam_cov = np.eye(3)
    active = [int(n) for n in np.flatnonzero(raw.has_state[0, :seq.N].numpy())]
    pos = {n: raw.pos[0, n].double().numpy() for n in active}
    cov = {n: _sym(raw.pos_cov[0, n].double().numpy()) for n in active}
    good = {n: p for n, p in pos.items() if np.isfinite(p).all() and _is_spd(cov[n])}
    _record(run, t, cam, cam_cov, good, cov)
    add_drift_covariance(run, t, cfg)
    sm, good = _fresh_window(cfg, seq, t, cam, cam_cov, good, cov)
    return sm, _sanitized(raw, cam, cam_cov, good, cov)


def _hold(run: Run, old: WindowSmoother, t: int, seq: Sequence,
          cfg: SmootherConfig) -> WindowSmoother:
    """The network failed on frame t: the frame keeps the last estimate (camera and positions
    of t - 1 with their covariances) and a fresh window starts there; the network goes on
    from its state of t - 1. Returns the new window."""
    _record_smoothed(run, old, old.frames())
    _clear(run, t)
    cam, cam_cov = run.camera[t - 1].copy(), _sym(run.camera_cov[t - 1])
    if not (np.isfinite(cam).all() and _is_spd(cam_cov, semi=True)):
        cam = cam if np.isfinite(cam).all() else np.zeros(3)
        cam_cov = np.eye(3)
    good = {int(n): run.positions[t - 1, n].copy() for n in range(seq.N)
            if np.isfinite(run.positions[t - 1, n]).all()
            and _is_spd(run.positions_cov[t - 1, n])}
    cov = {n: _sym(run.positions_cov[t - 1, n]) for n in good}
    _record(run, t, cam, cam_cov, good, cov)
    return _fresh_window(cfg, seq, t, cam, cam_cov, good, cov)[0]


def _fresh_window(cfg: SmootherConfig, seq: Sequence, t: int, cam, cam_cov, pos: dict,
                  cov: dict) -> tuple[WindowSmoother, dict]:
    """A new window whose first frame t is anchored by priors on ``cam`` (3,) and ``pos``
    (track -> (2,)) with their covariances; where that cannot be built, one holding the pose
    alone. Returns the window and the tracks it holds."""
    try:
        sm = WindowSmoother(cfg, seq.intrinsics, seq.camera_height)
        sm.add_frame(t, cam, pos, {}, {}, None, cam_prior_cov=cam_cov + 1e-6 * np.eye(3))
        for n, p in pos.items():
            sm.add_point_prior(t, n, p, cov[n] + 1e-6 * np.eye(2))
    except Exception:
        pos = {}
        sm = WindowSmoother(cfg, seq.intrinsics, seq.camera_height)
        sm.add_frame(t, cam, {}, {}, {}, None, cam_prior_cov=np.eye(3))
    try:
        sm.optimize()
    except Exception:
        pass
    return sm, pos


def _sanitized(raw: State, cam, cam_cov, pos: dict, cov: dict) -> State:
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


def run_one_step(model, seq: Sequence, cfg: SmootherConfig, smooth_states: bool = False,
                 preds: dict | None = None) -> Run:
    """Refine-on under the one-step protocol: for each t, a graph holding the ground-truth
    state of t - 1 and t - 2 fixed (tight priors) and frame t's nodes and factors."""
    from .metrics import gt_in_first_camera
    from .model.dataset import track_membership

    p = preds or one_step_predictions(model, [seq], smooth_states)[0]
    cam_gt, pos_gt = gt_in_first_camera(seq)
    run = Run(seq.T, seq.N)
    pos0, cov0 = frame0_backprojection(model, seq, smooth_states)
    o0 = np.flatnonzero(seq.observed[0])
    _record(run, 0, np.zeros(3), np.zeros((3, 3)), {int(n): pos0[n] for n in o0},
            {int(n): cov0[n] for n in o0})
    heights = TrackHeights(seq)
    for n, b in _boxes(seq, 0).items():
        heights.observe(n, b)
    member = track_membership(seq.observed, model.cfg.keep_frames) & np.isfinite(pos_gt[..., 0])
    tight = 1e-8
    for t in range(1, seq.T):
        t1 = time.perf_counter()
        boxes = _boxes(seq, t)
        for n, b in boxes.items():
            heights.observe(n, b)
        pred = Prediction(ego=p["ego"][t], ego_cov=p["ego_cov"][t], pos=p["pos"][t],
                          pos_cov=p["pos_cov"][t], vel=p["vel"][t], vel_cov=p["vel_cov"][t],
                          active=p["active"][t])
        active = [int(n) for n in np.flatnonzero(pred.active)]
        try:
            sm = WindowSmoother(cfg, seq.intrinsics, seq.camera_height)
            for f in (t - 2, t - 1):
                if f < 0:
                    continue
                nodes = {int(n): pos_gt[f, n] for n in np.flatnonzero(member[f])}
                sm.add_frame(f, cam_gt[f], nodes, {}, {}, None, cam_prior_cov=tight * np.eye(3))
                for n, q in nodes.items():
                    sm.add_point_prior(f, n, q, tight * np.eye(2))
            cam_init = geo.pose_compose(cam_gt[t - 1], pred.ego)
            pos_init = {n: geo.transform_from(cam_gt[t - 1], pred.pos[n]) for n in active}
            sm.add_frame(t, cam_init, pos_init, boxes, {n: heights.half(n) for n in boxes},
                         pred, half_height_std={n: heights.half_std(n) for n in boxes})
            sm.optimize()
            t_cov = time.perf_counter()
            est = sm.estimate(t)
            run.timing["covariance_ms"][t] = 1e3 * (time.perf_counter() - t_cov)
            _check_estimate(est)
            k = cfg.cov_scale
            _record(run, t, est.cam, k * est.cam_cov, est.pos,
                    {n: k * c for n, c in est.pos_cov.items()})
        except Exception:  # the smoother or GTSAM (any error): the network's estimate
            run.refine_failed[t] = True
            _clear(run, t)
            _record_one_step_prediction(run, t, cam_gt[t - 1], pred, active)
        run.timing["smoother_ms"][t] = 1e3 * (time.perf_counter() - t1) \
            - run.timing["covariance_ms"][t]
    return run


def _record_one_step_prediction(run: Run, t: int, prev: np.ndarray, pred: Prediction,
                                active: list[int]) -> None:
    """Frame t of a one-step run as the network alone gives it: its prediction composed with
    the (exact) ground-truth pose ``prev`` of t - 1, covariances rotated into world axes; only
    what is finite with a positive definite covariance (the pose held at ``prev`` where the
    network's ego-motion is not)."""
    G = np.eye(3)
    G[:2, :2] = geo.rot2(float(prev[2]))
    cam = geo.pose_compose(prev, pred.ego)
    cam_cov = _sym(G @ pred.ego_cov @ G.T)
    if not (np.isfinite(cam).all() and _is_spd(cam_cov)):
        cam, cam_cov = np.asarray(prev, dtype=np.float64), np.eye(3)
    pos, cov = {}, {}
    for n in active:
        p = geo.transform_from(prev, pred.pos[n])
        c = _sym(G[:2, :2] @ pred.pos_cov[n] @ G[:2, :2].T)
        if np.isfinite(p).all() and _is_spd(c):
            pos[n], cov[n] = p, c
    _record(run, t, cam, cam_cov, pos, cov)


def to_result(seq: Sequence, refined: Run | None, raw: dict, protocol: str,
              estimate: str = "online") -> Result:
    """A FORMAT.md result: ``refined`` (or the raw estimate again for refine-off) and
    ``raw`` (network alone, same protocol).

    ``estimate="smoothed"`` (a rollout run made with ``smoothed_cov``) puts the fixed-lag
    smoothed values and covariances under the main keys (``estimate_kind = "smoothed"``) and
    the online ones under ``online_*``; ``"online"`` (default) the reverse, as
    ``smoothed_*`` (their covariances only when the run made them)."""
    if estimate not in ("online", "smoothed"):
        raise ValueError(f"unknown estimate kind '{estimate}'")
    main = refined if refined is not None else None
    if estimate == "smoothed" and not (main and main.has_smoothed_cov):
        raise ValueError("a smoothed result needs a refined rollout run with smoothed_cov")
    extras = {"raw_camera_cov": raw["camera_cov"], "raw_positions_cov": raw["positions_cov"],
              "estimate_kind": np.array(estimate),
              "refine": np.array("on" if main else "off")}
    if not main:
        return tidy_result(Result(
            track_ids=seq.track_ids, camera=raw["camera"], positions=raw["positions"],
            camera_cov=raw["camera_cov"], positions_cov=raw["positions_cov"],
            raw_camera=raw["camera"], raw_positions=raw["positions"], protocol=protocol,
            extras=extras))
    online = {"camera": main.camera, "positions": main.positions,
              "camera_cov": main.camera_cov, "positions_cov": main.positions_cov}
    smoothed = {"camera": main.smoothed_camera, "positions": main.smoothed_positions}
    if main.has_smoothed_cov:
        smoothed["camera_cov"] = main.smoothed_camera_cov
        smoothed["positions_cov"] = main.smoothed_positions_cov
    first, other, prefix = ((online, smoothed, "smoothed") if estimate == "online"
                            else (smoothed, online, "online"))
    if protocol == "rollout":  # one-step frames are made one at a time: nothing is smoothed
        for k, v in other.items():
            extras[f"{prefix}_{k}"] = v
    extras["refine_failed"] = main.refine_failed
    for k, v in main.timing.items():
        extras[f"timing_{k}"] = v
    return tidy_result(Result(
        track_ids=seq.track_ids, camera=first["camera"], positions=first["positions"],
        camera_cov=first["camera_cov"], positions_cov=first["positions_cov"],
        raw_camera=raw["camera"], raw_positions=raw["positions"], protocol=protocol,
        extras=extras))


def tidy_result(res: Result) -> Result:
    """Every covariance of ``res`` made exactly symmetric, and each position estimate kept
    only with a symmetric positive definite covariance: a position (T, N, 2) whose covariance
    (T, N, 2, 2) is not finite or not positive definite becomes NaN with it, and so does a
    covariance without a finite position (main keys, ``raw_*``, ``smoothed_*``/``online_*``).
    Modifies and returns ``res``."""
    res.camera_cov = _sym(res.camera_cov)
    res.positions, res.positions_cov = _tidy_positions(res.positions, res.positions_cov)
    ex = res.extras
    if "raw_positions_cov" in ex:
        res.raw_positions, ex["raw_positions_cov"] = _tidy_positions(res.raw_positions,
                                                                     ex["raw_positions_cov"])
    for pre in ("raw", "smoothed", "online"):
        if f"{pre}_camera_cov" in ex:
            ex[f"{pre}_camera_cov"] = _sym(ex[f"{pre}_camera_cov"])
        if pre != "raw" and f"{pre}_positions_cov" in ex and f"{pre}_positions" in ex:
            ex[f"{pre}_positions"], ex[f"{pre}_positions_cov"] = _tidy_positions(
                ex[f"{pre}_positions"], ex[f"{pre}_positions_cov"])
    return res


def _tidy_positions(pos: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(pos (T, N, 2), cov (T, N, 2, 2))`` with the covariances symmetrised and both NaN
    wherever either is not finite or the covariance is not positive definite."""
    pos = np.array(pos, dtype=np.float64)
    cov = _sym(np.array(cov, dtype=np.float64))
    if pos.size == 0:
        return pos, cov
    ok = np.isfinite(pos).all(-1) & np.isfinite(cov).all((-1, -2))
    if ok.any():
        ok[ok] = np.linalg.eigvalsh(cov[ok]).min(-1) > 0
    pos[~ok] = np.nan
    cov[~ok] = np.nan
    return pos, cov
