"""The hybrid estimator: the network proposes, the window smoother refines, and the refined
state of frame t is the network's t - 1 state at t + 1.

:func:`run_rollout` is the online estimator over a whole sequence (reads no ground truth): a
loop over :class:`~hybrid_vb.online.OnlineCore`, the per-frame core that the live
:class:`~hybrid_vb.stream.OnlineEstimator` runs too. :func:`run_one_step` is the paper's
protocol (the state of t - 1 from ground truth, refined per frame with that state held fixed).
Both return a :class:`~hybrid_vb.result.Run`; :func:`~hybrid_vb.result.to_result` makes the
arrays of a FORMAT.md ``result.npz`` of it.

No exception from the network, the smoother or GTSAM on one frame ends a run: the frame keeps
the network's estimate (the prediction composed with the last state; where the network itself
fails, the last estimate held) and is flagged in ``refine_failed``; a fresh window starts there
(:mod:`hybrid_vb.fallback`). ``KeyboardInterrupt`` is never caught. Every recorded covariance is
symmetric positive definite (the first camera's gauge excepted: positive semi-definite) or NaN
with its estimate.
"""

from __future__ import annotations

import time

import numpy as np

from . import geometry as geo
from .cut_boxes import cut_columns
from .fallback import check_estimate as _check_estimate
from .model.rollout import Engine, frame0_backprojection, one_step_predictions
from .odometry import has_full_reading
from .online import OnlineCore
from .online_steps import prediction as _prediction  # noqa: F401  (re-exported)
from .records import drift_variance
from .records import is_spd as _is_spd
from .records import sym as _sym
from .result import (
    Run,
    add_drift_covariance,
    add_record,
    apply_smoothed,
    fill_smoothed,
    tidy_result,
    to_result,
)
from .result import record as _record
from .sequence import Sequence
from .smoother import Prediction, SmootherConfig, WindowSmoother
from .track_heights import (
    HEIGHT_BOUNDS,
    HEIGHT_FLOOR_STD,
    HEIGHT_PRIOR_STD,
    MIN_FOOT_ROW,
    TrackHeights,
)

__all__ = ["Run", "TrackHeights", "run_rollout", "run_one_step", "to_result", "tidy_result",
           "odometry_steps", "drift_variance", "add_drift_covariance", "Engine",
           "WindowSmoother", "HEIGHT_BOUNDS", "HEIGHT_FLOOR_STD", "HEIGHT_PRIOR_STD",
           "MIN_FOOT_ROW"]


def _boxes(seq: Sequence, t: int) -> dict[int, np.ndarray]:
    return {int(n): seq.boxes[t, n] for n in np.flatnonzero(seq.observed[t])}


def run_rollout(model, seq: Sequence, cfg: SmootherConfig, smooth_states: bool = False,
                progress=None, on_prediction=None, smoothed_cov: bool = False,
                batch: bool = False, batch_speed_prior: bool = True, guide=None) -> Run:
    """Online hybrid estimate of ``seq`` (boxes only; no ``gt_*`` key is read), frame by frame
    through one :class:`~hybrid_vb.online.OnlineCore` whose slots are the sequence's columns.

    ``progress(t)`` is called after each frame; ``on_prediction(t, Prediction)`` with each of
    the network's predictions (calibration uses it). The fixed-lag smoothed values (each frame
    as it leaves the window, the last window's at the end) are always recorded; with
    ``smoothed_cov`` also their marginal covariances (one more marginal per frame). With
    ``smooth_states`` the network reads Kalman-smoothed box tracks (the smoother the boxes).
    ``batch``: the smoothed arrays hold the batch solve of the whole sequence instead, with
    its covariances (:mod:`hybrid_vb.batch`; ``run.batch_failed`` says why it was not made;
    ``batch_speed_prior``: with its absolute-motion prior). ``guide``: the
    :class:`~hybrid_vb.online.OnlineCore` hook on the network's input state (probes)."""
    run = Run(seq.T, seq.N)
    run.has_smoothed_cov = smoothed_cov or batch
    odo = odometry_steps(seq)
    # full readings hold the scale and the common velocity in the graph
    full = odo is not None and has_full_reading(seq.odometry)
    kind = "batch" if batch else "covariances" if smoothed_cov else "values"
    core = OnlineCore(model, seq, cfg, smoothed=kind, full_odometry=full,
                      on_prediction=on_prediction, batch_speed_prior=batch_speed_prior,
                      guide=guide)
    core.reserve(range(seq.N))
    net = None
    if smooth_states:
        from .model.dataset import _smoothed_boxes

        nb = _smoothed_boxes(seq.boxes)
        net = [{int(n): nb[t, n] for n in np.flatnonzero(np.isfinite(nb[t, :, 0]))}
               for t in range(seq.T)]
    cut = cut_columns(seq)
    for t in range(seq.T):
        rec = core.step(_boxes(seq, t), None if odo is None or t == 0 else odo[t],
                        None if net is None else net[t], cut=cut[t])
        add_record(run, rec, recorder=_record)
        if progress is not None and t > 0:
            progress(t)
    for read in core.finish():
        apply_smoothed(run, read)
    run.batch_failed = core.batch_failed
    run.batch_unsettled = core.batch_unsettled
    fill_smoothed(run)
    return run


def odometry_steps(seq: Sequence) -> dict[int, tuple[np.ndarray, np.ndarray]] | None:
    """Frame t -> ``(reading of the step t - 1 -> t (3,), sigma (3,))`` of the sequence's
    odometry (FORMAT.md), None without one."""
    if seq.odometry is None:
        return None
    return {t: (seq.odometry[t - 1], seq.odometry_sigma) for t in range(1, seq.T)}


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
    cut = cut_columns(seq)

    def is_cut(t, n):
        return None if cut[t] is None else n in cut[t]

    for n, b in _boxes(seq, 0).items():
        heights.observe(n, b, is_cut(0, n))
    member = track_membership(seq.observed, model.cfg.keep_frames) & np.isfinite(pos_gt[..., 0])
    tight = 1e-8
    for t in range(1, seq.T):
        t1 = time.perf_counter()
        boxes = _boxes(seq, t)
        for n, b in boxes.items():
            heights.observe(n, b, is_cut(t, n))
        pred = Prediction(ego=p["ego"][t], ego_cov=p["ego_cov"][t], pos=p["pos"][t],
                          pos_cov=p["pos_cov"][t], vel=p["vel"][t], vel_cov=p["vel_cov"][t],
                          active=p["active"][t])
        active = [int(n) for n in np.flatnonzero(pred.active)]
        try:
            sm = WindowSmoother(cfg, seq.intrinsics, seq.camera_height, seq.image_size[1])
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
                         pred, half_height_std={n: heights.half_std(n) for n in boxes},
                         cut=cut[t])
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


def _clear(run: Run, t: int) -> None:
    """Forget what a failed attempt recorded for frame t."""
    run.camera[t], run.camera_cov[t] = np.nan, np.nan
    run.positions[t], run.positions_cov[t] = np.nan, np.nan
