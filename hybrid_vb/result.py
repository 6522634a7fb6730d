"""Result assembly: per-frame records into arrays, arrays into a FORMAT.md ``result.npz``.

:class:`Run` holds one run's per-frame arrays over a whole sequence (the online estimate, the
fixed-lag smoothed one, refine flags and timings); :func:`add_record` and
:func:`apply_smoothed` fill it from the online core's records (:mod:`hybrid_vb.online`).
:func:`to_result` makes the FORMAT.md result of a refined run and the network-alone
estimate, :func:`tidy_result` its covariance rule (a position is kept only with a symmetric
positive definite covariance).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import geometry as geo
from .records import FrameRecord, SmoothedRead, drift_variance, sym, yaw_drift_variance
from .sequence import Result, Sequence
from .smoother import SmootherConfig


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
        # the network's ego-motion std summed up to each frame (m; the records'
        # ``ego_std_sum``, the "network" drift ramp's clock); NaN where not recorded
        self.ego_std_sum = np.full(T, np.nan)
        # the drift variance (m^2) in each frame's world position covariances (online /
        # fixed-lag or batch): the covariance minus it times I is the graph's own marginal
        self.drift_var = np.zeros(T)
        self.smoothed_drift_var = np.zeros(T)
        # the network's yaw std summed up to each frame (rad; the yaw drift term's clock) and
        # the yaw drift variance (rad^2) in each frame's camera yaw variance
        self.yaw_std_sum = np.full(T, np.nan)
        self.yaw_drift_var = np.zeros(T)
        self.smoothed_yaw_drift_var = np.zeros(T)
        # the online estimate's covariance of each track relative to its frame's camera (camera
        # ground frame; records' ``rel_cov``): NaN where not refined
        self.rel_positions_cov = np.full((T, N, 2, 2), np.nan)
        self.timing = {k: np.zeros(T) for k in ("network_ms", "smoother_ms", "covariance_ms")}
        # fixed-lag smoothed values (frame t as it leaves the window); their covariances only
        # when the run was asked for them (``smoothed_cov``)
        self.smoothed_camera = np.full((T, 3), np.nan)
        self.smoothed_positions = np.full((T, N, 2), np.nan)
        self.smoothed_camera_cov = np.full((T, 3, 3), np.nan)
        self.smoothed_positions_cov = np.full((T, N, 2, 2), np.nan)
        # and their covariances relative to the frame's camera (as rel_positions_cov)
        self.smoothed_rel_positions_cov = np.full((T, N, 2, 2), np.nan)
        # what the reads added to those two beyond the graph's marginals, times I (m^2; the
        # batch's tracks out of view: SmoothedRead.unseen_var); 0: nothing
        self.smoothed_unseen_var = np.zeros((T, N))
        self.has_smoothed_cov = False
        # with a batch run (smoothed="batch"): the smoothed arrays hold the batch solve, and
        # this says why it was not made (None: made)
        self.batch_failed: str | None = None
        # and, when its plain Gauss-Newton ended at its cap still taking large steps, the
        # last step's largest entry (m or rad; None: settled)
        self.batch_unsettled: float | None = None


def record(run: Run, t: int, cam, cam_cov, pos: dict, pos_cov: dict) -> None:
    """Row t of the online estimate: camera, its covariance, and each track (column) of
    ``pos`` with its covariance from ``pos_cov``."""
    run.camera[t], run.camera_cov[t] = cam, cam_cov
    for n, p in pos.items():
        run.positions[t, n] = p
        run.positions_cov[t, n] = pos_cov[n]


def add_record(run: Run, rec: FrameRecord, row: int | None = None, columns=None,
               recorder=record) -> None:
    """Put a core's record into ``run`` at ``row`` (default ``rec.t``): the estimate (slot
    ``n`` into column ``columns[n]``, default ``n``), the refine flag, the timings and its
    fixed-lag reads (:func:`apply_smoothed`). ``columns`` may also be a function of the
    record's step giving that mapping; a slot it does not map is left out."""
    t = rec.t if row is None else row
    cols = _columns_of(columns, rec.t)
    col = (lambda n: n) if cols is None else cols.__getitem__
    keep = (lambda n: True) if cols is None else cols.__contains__
    recorder(run, t, rec.camera, rec.camera_cov,
             {col(n): p for n, p in rec.positions.items() if keep(n)},
             {col(n): c for n, c in rec.positions_cov.items() if keep(n)})
    run.refine_failed[t] = rec.refine_failed
    run.ego_std_sum[t] = rec.ego_std_sum
    run.drift_var[t] = rec.drift_var
    run.yaw_std_sum[t] = rec.yaw_std_sum
    run.yaw_drift_var[t] = rec.yaw_drift_var
    for n, c in rec.rel_cov.items():
        if keep(n):
            run.rel_positions_cov[t, col(n)] = c
    run.timing["network_ms"][t] = rec.network_ms
    run.timing["smoother_ms"][t] = rec.smoother_ms
    run.timing["covariance_ms"][t] = rec.covariance_ms
    for read in rec.smoothed:
        apply_smoothed(run, read, columns)


def apply_smoothed(run: Run, read: SmoothedRead, columns=None) -> None:
    """Write a fixed-lag read into the smoothed arrays of its frame (its covariances, plus
    the drift term of that frame, when it carries an estimate and the run keeps them);
    ``columns`` as :func:`add_record`'s, at the read's frame."""
    f = read.t
    cols = _columns_of(columns, f)
    col = (lambda n: n) if cols is None else cols.__getitem__
    keep = (lambda n: True) if cols is None else cols.__contains__
    run.smoothed_camera[f] = read.camera
    for n, p in read.positions.items():
        if keep(n):
            run.smoothed_positions[f, col(n)] = p
    if not run.has_smoothed_cov or read.camera_cov is None:
        return
    run.smoothed_camera_cov[f] = read.camera_cov
    for n, c in read.positions_cov.items():
        if keep(n):
            run.smoothed_positions_cov[f, col(n)] = c
    for n, c in (read.rel_cov or {}).items():
        if keep(n):
            run.smoothed_rel_positions_cov[f, col(n)] = c
    for n, v in (read.unseen_var or {}).items():
        if keep(n):
            run.smoothed_unseen_var[f, col(n)] = v
    add_drift_covariance(run, f, read.cfg, smoothed=True, ego_std_sum=read.ego_std_sum,
                         yaw_std_sum=read.yaw_std_sum)


def _columns_of(columns, t: int):
    """``columns`` at step ``t``: a mapping as it is, a function called."""
    return columns(t) if callable(columns) else columns


def fill_smoothed(run: Run) -> None:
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
    run.smoothed_drift_var[no_cov] = run.drift_var[no_cov]
    run.smoothed_yaw_drift_var[no_cov] = run.yaw_drift_var[no_cov]
    no_cov = ~np.isfinite(run.smoothed_positions_cov).all((-1, -2))
    run.smoothed_positions_cov[no_cov] = run.positions_cov[no_cov]
    run.smoothed_unseen_var[no_cov] = 0.0  # the online covariance: nothing added to it
    # a track whose value is the online one (lost above) is seen from the camera as online
    online = lost & ~np.isfinite(run.smoothed_rel_positions_cov).all((-1, -2))
    online &= np.isfinite(run.rel_positions_cov).all((-1, -2))
    run.smoothed_rel_positions_cov[online] = run.rel_positions_cov[online]


def add_drift_covariance(run: Run, t: int, cfg: SmootherConfig, smoothed: bool = False,
                         ego_std_sum: float | None = None,
                         yaw_std_sum: float | None = None) -> None:
    """Add the drift variance to the recorded world-frame covariances of frame t (the online
    ones, or with ``smoothed`` the fixed-lag ones): camera and every track shift together, so
    each position covariance grows by the same :func:`~hybrid_vb.records.drift_variance`
    times I (``ego_std_sum``: its clock, required in ``drift_mode="network"``), and the
    camera's yaw variance by :func:`~hybrid_vb.records.yaw_drift_variance` (``yaw_std_sum``:
    its clock, required with ``cfg.yaw_drift_sigma``)."""
    cam_cov = run.smoothed_camera_cov if smoothed else run.camera_cov
    dy = yaw_drift_variance(cfg, yaw_std_sum)
    (run.smoothed_yaw_drift_var if smoothed else run.yaw_drift_var)[t] = dy
    cam_cov[t, 2, 2] += dy
    d = drift_variance(cfg, t, ego_std_sum)
    (run.smoothed_drift_var if smoothed else run.drift_var)[t] = d
    if d == 0.0:
        return
    pos_cov = run.smoothed_positions_cov if smoothed else run.positions_cov
    cam_cov[t, :2, :2] += d * np.eye(2)
    ok = np.isfinite(pos_cov[t, :, 0, 0])
    pos_cov[t, ok] += d * np.eye(2)


def to_result(seq: Sequence, refined: Run | None, raw: dict, protocol: str,
              estimate: str = "online") -> Result:
    """A FORMAT.md result: ``refined`` (or the raw estimate again for refine-off) and
    ``raw`` (network alone, same protocol).

    ``estimate="smoothed"`` (a rollout run made with ``smoothed_cov``) puts the fixed-lag
    smoothed values and covariances under the main keys (``estimate_kind = "smoothed"``) and
    the online ones under ``online_*``; ``"online"`` (default) the reverse, as
    ``smoothed_*`` (their covariances only when the run made them). ``"batch"`` (a rollout
    run made with ``batch``, whose smoothed arrays hold the batch solve): the batch estimate
    under the main keys (``estimate_kind = "batch"``), the online one under ``online_*``, and
    ``batch_failed`` (bool, scalar): the batch solve was not made and the main keys hold the
    online estimate (:mod:`hybrid_vb.batch`); ``batch_unsettled`` (float, scalar): NaN, or the
    last step's largest entry (m or rad) of a plain Gauss-Newton solve that ended at its cap
    without settling (:attr:`hybrid_vb.batch.BatchGraph.unsettled`); ``unseen_variance``
    (T, N) m^2: what the batch's read added, times I, to ``positions_cov`` and
    ``rel_positions_cov`` of a track without a box at the frame
    (:func:`hybrid_vb.batch.widen_unseen`; 0: nothing, NaN: no estimate)."""
    if estimate not in ("online", "smoothed", "batch"):
        raise ValueError(f"unknown estimate kind '{estimate}'")
    main = refined if refined is not None else None
    if estimate != "online" and not (main and main.has_smoothed_cov):
        raise ValueError(f"a {estimate} result needs a refined rollout run with its "
                         "covariances")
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
              "camera_cov": main.camera_cov, "positions_cov": main.positions_cov,
              "drift_variance": main.drift_var, "yaw_drift_variance": main.yaw_drift_var}
    smoothed = {"camera": main.smoothed_camera, "positions": main.smoothed_positions}
    if main.has_smoothed_cov:
        smoothed["camera_cov"] = main.smoothed_camera_cov
        smoothed["positions_cov"] = main.smoothed_positions_cov
        smoothed["drift_variance"] = main.smoothed_drift_var
        smoothed["yaw_drift_variance"] = main.smoothed_yaw_drift_var
    first, other, prefix = ((online, smoothed, "smoothed") if estimate == "online"
                            else (smoothed, online, "online"))
    if protocol == "rollout":  # one-step frames are made one at a time: nothing is smoothed
        for k, v in other.items():
            extras[f"{prefix}_{k}"] = v
    extras["drift_variance"] = first["drift_variance"]
    extras["yaw_drift_variance"] = first["yaw_drift_variance"]
    if protocol == "rollout":  # each track relative to its camera, of the main estimate
        extras["rel_positions_cov"] = (main.rel_positions_cov if estimate == "online"
                                       else main.smoothed_rel_positions_cov)
    if estimate == "batch":
        extras["batch_failed"] = np.array(main.batch_failed is not None)
        extras["unseen_variance"] = main.smoothed_unseen_var
        last = main.batch_unsettled
        extras["batch_unsettled"] = np.array(np.nan if last is None else float(last))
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
    Frame 0's camera is the world origin by definition (FORMAT.md): where an estimate's first
    pose is within :data:`GAUGE_ROUND` of it (the gauge prior's rounding, ~1e-30), it is written
    as exact zeros. Modifies and returns ``res``."""
    res.camera = _exact_origin(res.camera)
    res.raw_camera = _exact_origin(res.raw_camera)
    for k in ("online_camera", "smoothed_camera"):
        if k in res.extras:
            res.extras[k] = _exact_origin(res.extras[k])
    res.camera_cov = sym(res.camera_cov)
    res.positions, res.positions_cov = _tidy_positions(res.positions, res.positions_cov)
    ex = res.extras
    if "raw_positions_cov" in ex:
        res.raw_positions, ex["raw_positions_cov"] = _tidy_positions(res.raw_positions,
                                                                     ex["raw_positions_cov"])
    if "unseen_variance" in ex:  # NaN where the main keys have no position, as their cov
        ex["unseen_variance"] = np.where(np.isfinite(res.positions).all(-1),
                                         np.asarray(ex["unseen_variance"], float), np.nan)
    if "rel_positions_cov" in ex:  # the main keys' tracks, seen from their frame's camera
        _, rel_cov = _tidy_positions(res.positions, ex["rel_positions_cov"])
        ok = np.isfinite(rel_cov).all((-1, -2))
        ex["rel_positions_cov"] = rel_cov
        rel = geo.transform_to(np.asarray(res.camera, dtype=np.float64)[:, None, :],
                               res.positions)
        rel[~ok] = np.nan
        ex["rel_positions"] = rel
    for pre in ("raw", "smoothed", "online"):
        if f"{pre}_camera_cov" in ex:
            ex[f"{pre}_camera_cov"] = sym(ex[f"{pre}_camera_cov"])
        if pre != "raw" and f"{pre}_positions_cov" in ex and f"{pre}_positions" in ex:
            ex[f"{pre}_positions"], ex[f"{pre}_positions_cov"] = _tidy_positions(
                ex[f"{pre}_positions"], ex[f"{pre}_positions_cov"])
    return res


GAUGE_ROUND = 1e-9  # m, rad: a first pose this close to the origin is the origin


def _exact_origin(cam):
    """``cam`` (T, 3) with row 0 set to exact zeros when every entry is within
    :data:`GAUGE_ROUND` of 0 (else unchanged; None passes)."""
    if cam is None:
        return cam
    cam = np.array(cam, dtype=np.float64)
    if cam.ndim == 2 and cam.shape[0] and np.all(np.abs(cam[0]) < GAUGE_ROUND):
        cam[0] = 0.0
    return cam


def _tidy_positions(pos: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(pos (T, N, 2), cov (T, N, 2, 2))`` with the covariances symmetrised and both NaN
    wherever either is not finite or the covariance is not positive definite."""
    pos = np.array(pos, dtype=np.float64)
    cov = sym(np.array(cov, dtype=np.float64))
    if pos.size == 0:
        return pos, cov
    ok = np.isfinite(pos).all(-1) & np.isfinite(cov).all((-1, -2))
    if ok.any():
        ok[ok] = np.linalg.eigvalsh(cov[ok]).min(-1) > 0
    pos[~ok] = np.nan
    cov[~ok] = np.nan
    return pos, cov
