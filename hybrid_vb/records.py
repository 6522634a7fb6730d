"""Per-frame records of the online estimator (:mod:`hybrid_vb.online`) and the checks on them.

A :class:`FrameRecord` is what one step of the estimator keeps for its frame; a
:class:`SmoothedRead` the window's fixed-lag values of an earlier frame. :func:`sym` and
:func:`is_spd` are the covariance checks every estimate passes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .smoother import SmootherConfig


@dataclass
class SmoothedRead:
    """The window's values of an earlier frame ``t`` read as it leaves the window (or at a
    restart, or at the end): camera (3,), positions (slot -> (2,)) and, when covariances were
    asked for and the marginal succeeded, ``camera_cov`` (3, 3), ``positions_cov`` (slot ->
    (2, 2)), world axes, and ``rel_cov`` (slot -> (2, 2), relative to the frame's camera),
    without the drift term (:func:`hybrid_vb.result.apply_smoothed` adds
    that of ``cfg``)."""

    t: int
    camera: np.ndarray
    positions: dict[int, np.ndarray]
    camera_cov: np.ndarray | None = None
    positions_cov: dict[int, np.ndarray] | None = None
    cfg: SmootherConfig | None = None
    # the network's summed ego-motion std up to this frame (m; the "network" drift ramp's
    # clock, :func:`drift_variance`); None: not known (a "covariance" ramp needs only t)
    ego_std_sum: float | None = None
    # with the covariances: each track's covariance relative to the frame's camera (slot ->
    # (2, 2), that camera's ground frame; the Estimate's rel_cov, no drift term)
    rel_cov: dict[int, np.ndarray] | None = None
    # the network's yaw std summed up to this frame (rad; the yaw drift term's clock,
    # :func:`yaw_drift_variance`); None: not known
    yaw_std_sum: float | None = None
    # with the covariances: slot -> what the read added to ``positions_cov`` and ``rel_cov``
    # beyond the graph's marginal, times I (m^2; the batch's tracks out of view,
    # :func:`hybrid_vb.batch.widen_unseen`); None or absent: nothing
    unseen_var: dict[int, float] | None = None


@dataclass
class FrameRecord:
    """What one step records for its frame ``t`` (world = first camera frame, world axes):
    ``camera`` (3,), ``camera_cov`` (3, 3), ``positions`` / ``positions_cov`` (slot -> (2,) /
    (2, 2); only estimated tracks), ``refine_failed``, per-part milliseconds, the fixed-lag
    reads of earlier frames made during the step (in order) and ``ego_std_sum``, the network's
    ego-motion std summed over the steps up to t (m; :func:`ego_step_std`)."""

    t: int
    camera: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    camera_cov: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    positions: dict[int, np.ndarray] = field(default_factory=dict)
    positions_cov: dict[int, np.ndarray] = field(default_factory=dict)
    refine_failed: bool = False
    network_ms: float = 0.0
    smoother_ms: float = 0.0
    covariance_ms: float = 0.0
    smoothed: list[SmoothedRead] = field(default_factory=list)
    ego_std_sum: float = 0.0
    # the network's yaw std summed over the steps up to t (rad; :func:`yaw_drift_variance`)
    yaw_std_sum: float = 0.0
    # the drift variance (m^2) :func:`add_drift` added to every world position covariance of
    # this frame (camera x, y and each track): the rest is the graph's own marginal
    drift_var: float = 0.0
    # ... and the yaw drift variance (rad^2) it added to the camera's yaw variance
    yaw_drift_var: float = 0.0
    # slot -> (2, 2): the covariance of each track's position relative to this frame's camera
    # (its ground frame, x forward, y left) from the window's joint marginal; the drift term
    # does not enter it. Empty where the frame was not refined (a fallback, refine off)
    rel_cov: dict[int, np.ndarray] = field(default_factory=dict)

    def record(self, cam, cam_cov, pos: dict, pos_cov: dict) -> None:
        """Set the estimate (copies): camera, its covariance, and each track of ``pos`` with
        its covariance from ``pos_cov``."""
        self.camera = np.array(cam, dtype=np.float64)
        self.camera_cov = np.array(cam_cov, dtype=np.float64)
        for n, p in pos.items():
            self.positions[n] = np.array(p, dtype=np.float64)
            self.positions_cov[n] = np.array(pos_cov[n], dtype=np.float64)

    def clear(self) -> None:
        """Forget what a failed attempt recorded."""
        self.camera = np.full(3, np.nan)
        self.camera_cov = np.full((3, 3), np.nan)
        self.positions, self.positions_cov = {}, {}
        self.drift_var = 0.0
        self.yaw_drift_var = 0.0
        self.rel_cov = {}


def ego_step_std(ego_cov) -> float:
    """The planar std (m) of one network ego-motion step: ``sqrt(var_x + var_y)`` of its
    covariance (3, 3) (rotation-invariant: the same for any heading)."""
    c = np.asarray(ego_cov, dtype=np.float64)
    return float(np.sqrt(max(c[0, 0] + c[1, 1], 0.0)))


def yaw_step_std(ego_cov) -> float:
    """The yaw std (rad) of one network ego-motion step: ``sqrt(var_yaw)`` of its covariance
    (3, 3)."""
    return float(np.sqrt(max(float(np.asarray(ego_cov, dtype=np.float64)[2, 2]), 0.0)))


class DriftClock:
    """The "network" drift ramp's clock of one sequence (:func:`drift_variance`): per frame t,
    the network's planar ego-motion std summed over the steps 1..t (m). A step without a
    prediction (the network failed) counts as the last step that had one. ``keep``: how many
    frames behind the newest stay readable (None: all, e.g. for a batch read at the end), so
    that a live stream's memory stays bounded."""

    def __init__(self, keep: int | None = None):
        self.keep = keep
        self._sums: dict[int, float] = {}
        self._yaw_sums: dict[int, float] = {}
        self._last_std = 0.0
        self._last_yaw_std = 0.0

    def tick(self, t: int, ego_cov=None, yaw_step: float | None = None) -> float:
        """Frame t's sum: that of t - 1 plus :func:`ego_step_std` of ``ego_cov`` (3, 3) (the
        last step's where it is None or not finite; 0 at frame 0). The yaw's sum (:meth:`yaw`)
        ticks with it by :func:`yaw_step_std` of the same step, or by ``yaw_step`` where given
        (a step with an odometry yaw reading: :func:`odometry_yaw_step`)."""
        if t > 0 and ego_cov is not None and np.isfinite(ego_cov).all():
            self._last_std = ego_step_std(ego_cov)
            self._last_yaw_std = yaw_step_std(ego_cov)
        s = self._sums.get(t - 1, 0.0) + (self._last_std if t > 0 else 0.0)
        self._sums[t] = s
        dy = self._last_yaw_std if yaw_step is None else float(yaw_step)
        self._yaw_sums[t] = self._yaw_sums.get(t - 1, 0.0) + (dy if t > 0 else 0.0)
        if self.keep is not None:  # frames tick in order: one falls out per frame
            self._sums.pop(t - self.keep - 1, None)
            self._yaw_sums.pop(t - self.keep - 1, None)
        return s

    def get(self, t: int) -> float | None:
        """Frame t's sum, or None where it is not (or no longer) kept."""
        return self._sums.get(t)

    def yaw(self, t: int) -> float | None:
        """Frame t's sum of the network's yaw stds (rad), or None where it is not kept."""
        return self._yaw_sums.get(t)


def drift_variance(cfg: SmootherConfig, t: int, ego_std_sum: float | None = None) -> float:
    """The variance (m^2, per axis) that the unobservable common velocity of camera and crowd
    adds to every world position of frame t (0 without a ramp: ``cfg.drift_sigma`` None or
    ``drift_mode="graph"``).

    - ``drift_mode="covariance"``: ``(t sigma)^2``, a velocity error of std ``sigma`` (m per
      step), the same on every step;
    - ``drift_mode="network"``: ``(sigma S_t)^2`` with ``S_t = ego_std_sum`` the network's
      planar ego-motion std summed over the steps 1..t (m; :func:`ego_step_std`), ``sigma``
      unitless: each step's error is taken as fully correlated with the others (a common
      velocity), scaled by the network's own uncertainty of that step, so the ramp climbs
      where the network is unsure (few people in view, a new camera) and stays low in a
      dense crowd. ``ego_std_sum`` is required.
    """
    if cfg.drift_sigma is None or cfg.drift_mode not in ("covariance", "network"):
        return 0.0
    if cfg.drift_mode == "covariance":
        return float((t * cfg.drift_sigma) ** 2)
    if ego_std_sum is None or not np.isfinite(ego_std_sum):
        raise ValueError(f"frame {t}: the network drift ramp needs the summed ego-motion std")
    return float((ego_std_sum * cfg.drift_sigma) ** 2)


def yaw_drift_variance(cfg: SmootherConfig, yaw_std_sum: float | None) -> float:
    """The variance (rad^2) that the rollout's persistent yaw error adds to the camera's yaw of
    a frame: ``(sigma Y_t)^2``, ``Y_t = yaw_std_sum`` the network's yaw std summed over the
    steps 1..t (:func:`yaw_step_std`; a step with an odometry yaw reading counts
    :func:`odometry_yaw_step` instead), ``sigma = cfg.yaw_drift_sigma`` (unitless; 0 where it
    is None). The position ramp's rule for the heading: each step's yaw error taken as fully
    correlated with the others, scaled by the network's own uncertainty of that step; the
    graph, which counts them as independent, would be too sure of the heading (val yaw in95
    about 0.5 without it)."""
    if cfg.yaw_drift_sigma is None:
        return 0.0
    if yaw_std_sum is None or not np.isfinite(yaw_std_sum):
        raise ValueError("the yaw drift term needs the summed network yaw std")
    return float((yaw_std_sum * cfg.yaw_drift_sigma) ** 2)


def tick_record(rec: FrameRecord, clock: DriftClock, ego_cov=None,
                yaw_step: float | None = None) -> None:
    """Tick ``clock`` for frame ``rec.t`` (:meth:`DriftClock.tick`) and set the record's two
    clocks, ``ego_std_sum`` and ``yaw_std_sum``."""
    rec.ego_std_sum = clock.tick(rec.t, ego_cov, yaw_step=yaw_step)
    rec.yaw_std_sum = clock.yaw(rec.t)


def odometry_yaw_step(cfg: SmootherConfig, odometry) -> float | None:
    """What a step with an odometry yaw reading counts on the yaw drift's clock, in the
    network's units (so that :func:`yaw_drift_variance`'s std grows by
    ``cfg.odometry_yaw_drift_sigma`` rad on a step with a full reading, by
    ``cfg.gyro_yaw_drift_sigma`` on one with a yaw-only reading: that sigma over
    ``yaw_drift_sigma``), or None (the step counts the network's own yaw std: no reading, or
    a sigma None). ``odometry``: the step's ``(reading (3,), sigma (3,))`` or None; the
    sigma above is scaled by the reading's stated yaw sigma over the one it was chosen at
    (:meth:`~hybrid_vb.smoother.SmootherConfig.odometry_ramp_ratio`). A
    reading's yaw error persists (a wheel's or a gyro's yaw bias), which the graph, counting
    the readings as independent, does not know."""
    if odometry is None or cfg.yaw_drift_sigma is None:
        return None
    r = np.asarray(odometry[0], dtype=np.float64)
    if not np.isfinite(r[2]):
        return None
    sigma = cfg.odometry_yaw_drift_sigma if np.isfinite(r).all() else cfg.gyro_yaw_drift_sigma
    if sigma is None:
        return None
    # scaled by the reading's stated yaw sigma over the one the ramp was chosen at
    return float(sigma) * cfg.odometry_ramp_ratio(odometry[1])[1] / float(cfg.yaw_drift_sigma)


def add_drift(rec: FrameRecord, cfg: SmootherConfig) -> None:
    """Add the drift variance of frame ``rec.t`` (:func:`drift_variance`, clocked by
    ``rec.ego_std_sum``) to its recorded covariances: camera and every track shift together,
    so each position covariance grows by the same multiple of I; the camera's yaw variance
    grows by :func:`yaw_drift_variance` (clocked by ``rec.yaw_std_sum``)."""
    dy = yaw_drift_variance(cfg, rec.yaw_std_sum)
    rec.yaw_drift_var += dy
    rec.camera_cov[2, 2] += dy
    d = drift_variance(cfg, rec.t, rec.ego_std_sum)
    rec.drift_var += d
    if d == 0.0:
        return
    rec.camera_cov[:2, :2] += d * np.eye(2)
    for c in rec.positions_cov.values():
        if np.isfinite(c[0, 0]):
            c += d * np.eye(2)


def sym(c: np.ndarray) -> np.ndarray:
    """``c`` (..., k, k) made exactly symmetric: ``(c + c^T) / 2`` (float64)."""
    c = np.asarray(c, dtype=np.float64)
    return 0.5 * (c + np.swapaxes(c, -1, -2))


def is_spd(c: np.ndarray, semi: bool = False) -> bool:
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
