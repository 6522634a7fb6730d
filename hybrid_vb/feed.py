"""The file path on the stream: a whole sequence fed frame by frame through
:class:`~hybrid_vb.stream.OnlineEstimator`, so that a file and a live stream cannot drift apart.

:func:`run_file` feeds every input frame (its usable boxes, its timestamp ``frame * dt``, its
odometry reading) to two estimators — the network alone and, with refinement, the hybrid —
and assembles their keyframe records into the arrays of a FORMAT.md result over the keyframes
(:func:`hybrid_vb.result.to_result`). The stream's clock picks the keyframes; for every rate
a file may have (:func:`hybrid_vb.framerate.plan_keyframes`) they are the file's.
:func:`hybrid_vb.framerate.expand_result` then gives the other rows (interpolated: a file
can look ahead, a stream cannot).
"""

from __future__ import annotations

import time

import numpy as np

from .framerate import NETWORK_DT, Keyframes, compose_odometry
from .odometry import has_full_reading
from .result import Run, add_record, apply_smoothed, fill_smoothed, to_result
from .sequence import Result, Sequence


def full_odometry(seq: Sequence, kf: Keyframes) -> bool:
    """The sequence has at least one full odometry reading between two of ``kf``'s keyframes
    (the smoother then leans on the readings for scale: ``wheel_odometry``)."""
    if seq.odometry is None:
        return False
    return has_full_reading(seq.odometry if kf.identity
                            else compose_odometry(seq.odometry, kf.index))


def _bottom_cut(seq: Sequence):
    """``cut(i)``: the track ids of input frame ``i`` whose box the image's bottom border cut,
    as ``import-mot`` judged them before undistorting or levelling the boxes (its
    ``bottom_cut`` extra); None for a file without it (each box is then judged against the
    image height)."""
    from .cut_boxes import cut_columns

    cols = cut_columns(seq)
    return lambda i: None if cols[i] is None else {int(seq.track_ids[n]) for n in cols[i]}


def frame_boxes(seq: Sequence, i: int) -> dict[int, np.ndarray]:
    """Track id -> box of every track observed on input frame ``i``."""
    return {int(seq.track_ids[n]): seq.boxes[i, n] for n in np.flatnonzero(seq.observed[i])}


def run_file(estimator, seq: Sequence, kf: Keyframes, refine: bool, estimate: str = "online",
             progress=None) -> tuple[Result, Keyframes, float, float]:
    """Rollout of ``seq`` (its usable boxes: :func:`hybrid_vb.inputs.drop_unusable_boxes`
    first) through the stream, with the loaded ``estimator`` (:class:`hybrid_vb.smooth.
    Estimator`); ``kf``: the file's keyframe plan (it decides ``wheel_odometry``).

    Returns ``(result over the keyframes, the keyframes the stream took, seconds of the
    network alone, seconds of the hybrid)``; ``estimate`` as :func:`~hybrid_vb.result.
    to_result`. ``progress(k)`` is called after each keyframe k >= 1."""
    from .stream import OnlineEstimator

    full = full_odometry(seq, kf)
    raw_est = OnlineEstimator._for_file(estimator, seq, False, "off", full)
    reads = {"smoothed": "covariances", "batch": "batch"}.get(estimate, "values")
    ref_est = (OnlineEstimator._for_file(estimator, seq, True, reads, full) if refine
               else None)
    stamps = np.arange(seq.T) * float(seq.dt)
    cut = _bottom_cut(seq)
    keys, raw_recs, ref_recs = [], [], []
    t_raw = t_ref = 0.0
    for i in range(seq.T):
        boxes = frame_boxes(seq, i)
        odo = None if seq.odometry is None or i == 0 else (seq.odometry[i - 1],
                                                           seq.odometry_sigma)
        t0 = time.perf_counter()
        e = raw_est.update(boxes, stamps[i], odo, _cut=cut(i))
        t_raw += time.perf_counter() - t0
        if e.keyframe:
            keys.append(i)
            raw_recs.append(raw_est.last_record)
        if ref_est is not None:
            t0 = time.perf_counter()
            r = ref_est.update(boxes, stamps[i], odo, _cut=cut(i))
            t_ref += time.perf_counter() - t0
            if r.keyframe:
                ref_recs.append(ref_est.last_record)
        if e.keyframe and len(keys) > 1 and progress is not None:
            progress(len(keys) - 1)
    K, N = len(keys), seq.N
    raw_run = Run(K, N)
    cols = raw_est._columns(seq.track_ids)
    for rec in raw_recs:
        add_record(raw_run, rec, columns=cols)
    raw = {"camera": raw_run.camera, "camera_cov": raw_run.camera_cov,
           "positions": raw_run.positions, "positions_cov": raw_run.positions_cov}
    refined = None
    if ref_est is not None:
        refined = Run(K, N)
        refined.has_smoothed_cov = estimate in ("smoothed", "batch")
        cols = ref_est._columns(seq.track_ids)
        for rec in ref_recs:
            add_record(refined, rec, columns=cols)
        for read in ref_est._finish():
            apply_smoothed(refined, read, cols)
        refined.batch_failed = ref_est._core.batch_failed
        refined.batch_unsettled = ref_est._core.batch_unsettled
        fill_smoothed(refined)
    took = Keyframes(np.asarray(keys, dtype=np.int64), seq.T, float(seq.dt), NETWORK_DT)
    return to_result(seq, refined, raw, "rollout", estimate), took, t_raw, t_ref
