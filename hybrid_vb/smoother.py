"""The sliding-window GTSAM factor graph of the hybrid estimator.

Variables: one ``Pose2`` camera node ``x_t`` per frame and one ``Point2`` node per track that
the network predicts at t (observed, or in its state). Factors per frame t (``factors/``):

- ``BetweenFactorPose2(x_t-1, x_t)``: the network's ego-motion, its covariance times
  ``ego_scale``;
- reprojection of each observed box centre through the track's half-height point (pixels,
  Huber kernel), the height estimated from that track's boxes; or (``reproject="foot"``)
  of the box's bottom centre through the track's ground point, which needs no height (row
  noise ``FOOT_ROW_NOISE`` times ``pixel_sigma``: one edge, not the mean of two), except
  for a box the image's bottom border may have cut (``image_height``), which keeps the
  half-height point (its top edge through the head where that point is not below the camera:
  ``clipped_head``, :func:`head_instead`);
- the network's relative position of each track in camera t - 1 (``rel_scale``) and its
  velocity (``vel_scale``), widened by ``1 + corr (N - 1)`` for the within-frame correlation
  of their errors (``rel_corr`` / ``vel_corr``);
- constant velocity over each track's last three nodes (C++ ``LinearContainerFactor``);
- a gauge prior on the first camera;
- where the sequence has odometry (FORMAT.md), its reading of the step t - 1 -> t: gtsam's
  ``BetweenFactorPose2`` for a full reading, a yaw-only factor for a gyroscope's
  (``factors/odometry.py``), with the stated sigmas.

:meth:`WindowSmoother.optimize` runs Gauss-Newton (Levenberg-style damping when a step fails)
in a Python loop over ``graph.linearize`` / ``graph.error``, which never copies the ``Values``
into Python callbacks the way gtsam's own optimizers do. Factors whose newest frame is more than
``relin_frames`` old are frozen into ``LinearContainerFactor``s at their current linearisation
point (as ISAM2 leaves converged variables unrelinearised); ``relin_frames=None`` relinearises
everything. Frames leaving the window are marginalised exactly: the linearised factors touching
them are eliminated and the remainder is kept as a linear prior on the separator.
Marginal covariances come from the joint marginal of the current frame's nodes.

:class:`WindowSmoother` is split by job: this module builds the graph (nodes and factors per
frame); ``smoother_solve.py`` (:class:`~hybrid_vb.smoother_solve.SolveMixin`) optimises it and
reads the estimates out; ``smoother_window.py`` (:class:`~hybrid_vb.smoother_window.WindowMixin`)
freezes and marginalises old frames; ``smoother_variables.py``
(:class:`~hybrid_vb.smoother_variables.VariablesMixin`) adds the odometry's reading factors and
the variables beyond poses and points (the yaw bias, the drift); ``smoother_base.py`` holds
the keys, the factor record and :class:`SmootherFailure`, all importable from here.
"""

from __future__ import annotations

import gtsam
import numpy as np

from factors import (
    make_constant_velocity_factor,
    make_ego_motion_factor,
    make_relative_position_factor,
    make_reprojection_factor,
    make_velocity_factor,
)
from factors.camera_motion import make_camera_constant_velocity_factor
from factors.drift import (
    make_ego_motion_body_drift_factor,
    make_ego_motion_drift_factor,
    make_relative_position_body_drift_factor,
    make_relative_position_drift_factor,
    make_velocity_body_drift_factor,
    make_velocity_drift_factor,
)
from factors.speed_prior import SpeedPrior, make_camera_speed_factor, make_point_speed_factor

from . import geometry as geo
from .records import ego_step_std
from .smoother_base import SLOT as SLOT
from .smoother_base import SmootherFailure, _Factor, bkey, pkey, vkey, xkey
from .smoother_base import _frame_of as _frame_of
from .smoother_base import _is_pose_key as _is_pose_key
from .smoother_base import _key_dim as _key_dim
from .smoother_config import Estimate, Prediction, SmootherConfig
from .smoother_solve import SolveMixin
from .smoother_solve import _max_abs as _max_abs
from .smoother_solve import _reorder as _reorder
from .smoother_solve import _short as _short
from .smoother_solve import _whitened_R as _whitened_R
from .smoother_variables import VariablesMixin
from .smoother_window import WindowMixin

__all__ = ["Estimate", "Prediction", "SmootherConfig", "SmootherFailure", "WindowSmoother",
           "bkey", "clipped_bottom", "correlation_inflation", "head_instead", "pkey", "vkey",
           "xkey"]

# reproject="foot": the row noise of a box's bottom edge over ``pixel_sigma`` (calibrated on
# box centres, the mean of two edges: with independent edge noise the centre's is 1 / sqrt 2
# of one edge's)
FOOT_ROW_NOISE = float(np.sqrt(2.0))
# px: a box whose bottom edge lies this close to the image's bottom border may have been cut
# there (a detector clips its boxes to the image): its bottom is no foot, and the factor goes
# through its half-height point instead. A bottom edge further below the border was not cut
# (the box reaches past the image: a renderer's or a tracker's extrapolation) and is kept
CLIPPED_BOTTOM_PX = 1.0


#: the choices of SmootherConfig.clipped_head
CLIPPED_HEAD = ("never", "above", "nearer")


def head_instead(choice: str, box, half_height: float, camera_height: float) -> bool:
    """Whether a box cut at the image's bottom border (:func:`clipped_bottom`) is reprojected
    through the head (its top edge, height ``2 half_height``) rather than its centre through
    the half-height point, by ``SmootherConfig.clipped_head`` ``choice``; never for a box
    whose top is cut too (``v_min <=`` :data:`CLIPPED_BOTTOM_PX`). Heights in metres."""
    if choice == "never" or float(box[1]) <= CLIPPED_BOTTOM_PX:
        return False
    if choice == "above":
        return camera_height <= half_height
    return camera_height < 1.5 * half_height  # "nearer": |2h - c| > |c - h|


def clipped_bottom(box, image_height: float) -> bool:
    """Whether ``box`` ``[u_min, v_min, u_max, v_max]`` (px) may have been cut by the bottom
    border of an image ``image_height`` rows high: ``|v_max - image_height| <=``
    :data:`CLIPPED_BOTTOM_PX`."""
    return abs(float(box[3]) - float(image_height)) <= CLIPPED_BOTTOM_PX


class WindowSmoother(SolveMixin, WindowMixin, VariablesMixin):
    """Fixed-lag smoother over the last ``cfg.window`` frames of one sequence."""

    def __init__(self, cfg: SmootherConfig, intrinsics, camera_height: float,
                 image_height: float | None = None):
        for name, allowed in (("feedback", ("refined", "network")),
                              ("reproject", ("centre", "foot")),
                              ("clipped_head", CLIPPED_HEAD),
                              ("drift_mode", ("covariance", "network", "graph")),
                              ("rel_anchor", ("previous", "current")),
                              ("odometry_rel_anchor", ("previous", "current"))):
            if getattr(cfg, name) not in allowed:
                raise ValueError(f"SmootherConfig.{name} must be one of {allowed}, "
                                 f"got {getattr(cfg, name)!r}")
        for name in ("rel_range_px", "batch_rel_range_px"):
            v = getattr(cfg, name)
            if (v is not None or not name.startswith("batch_")) and not (
                    isinstance(v, (int, float)) and np.isfinite(v) and v >= 0.0):
                raise ValueError(f"SmootherConfig.{name} must be >= 0 (px), got {v!r}")
        for name in ("rel_seen_scale", "batch_rel_seen_scale", "rel_unseen_scale",
                     "odometry_rel_seen_scale", "odometry_rel_unseen_scale"):
            v = getattr(cfg, name)
            if (v is not None or not name.startswith(("batch_", "odometry_"))) and not (
                    isinstance(v, (int, float)) and np.isfinite(v) and v > 0.0):
                raise ValueError(f"SmootherConfig.{name} must be > 0, got {v!r}")
        for name in ("rel_range_world", "cov_at_final"):
            if not isinstance(getattr(cfg, name), (bool, np.bool_)):
                raise ValueError(f"SmootherConfig.{name} must be True or False, "
                                 f"got {getattr(cfg, name)!r}")
        for name in ("accel_sigma", "odometry_accel_sigma"):
            v = getattr(cfg, name)
            if v is not None and not (np.isfinite(v) and v > 0.0):
                raise ValueError(f"SmootherConfig.{name} must be > 0 (m per step^2), got {v!r}")
        for name in ("rel_corr", "vel_corr"):
            if not 0.0 <= getattr(cfg, name) <= 1.0:
                raise ValueError(f"SmootherConfig.{name} must lie in [0, 1], "
                                 f"got {getattr(cfg, name)!r}")
        self.cfg = cfg
        self.K = np.asarray(intrinsics, dtype=np.float64)
        self.cam_h = float(camera_height)
        # rows of the image (px; None: unknown, no box counts as cut at the border)
        self.image_h = None if image_height is None else float(image_height)
        self.values = gtsam.Values()
        self.factors: list[_Factor] = []
        self.tracks: dict[int, list[int]] = {}  # frame -> tracks with a node
        self._track_sets: dict[int, set] = {}
        self._seen: dict[int, set] = {}  # frame -> tracks with a box (a reprojection factor)
        self.drift: set[int] = set()  # frames with a drift variable
        # one common drift variable of the whole sequence (hybrid_vb.batch's covariance
        # graph): (its prior std, "network" | "steps": what scales it on each step, "world" |
        # "body": its frame), or None
        self.common_drift: tuple[float, str, str] | None = None
        #: the clock of drift_mode="graph"'s walking drift: "steps" (each step's learned
        #: priors carry V_t) or "network" (V_t times that step's network ego-motion std, or
        #: ``hypot(walk_floor, std)`` with a floor in m: a step the network is sure of still
        #: carries some of the drift)
        self.walk_clock = "steps"
        self.walk_floor = 0.0
        self._bt = None  # Bayes tree of the last elimination (reused for the covariances)
        self.iterations = 0

    # ------------------------------------------------------------------ building
    def frames(self) -> list[int]:
        return sorted(self.tracks)

    def box_frames(self) -> dict[int, list[int]]:
        """Track -> the frames of the window where it has a box (a reprojection factor), in
        order."""
        out: dict[int, list[int]] = {}
        for t in sorted(self._seen):
            for n in self._seen[t]:
                out.setdefault(int(n), []).append(t)
        return out

    def has_node(self, t: int, n: int) -> bool:
        return t in self.tracks and n in self._track_sets[t]

    def add_frame(self, t: int, cam_init, pos_init: dict[int, np.ndarray],
                  boxes: dict[int, np.ndarray], half_heights: dict[int, float],
                  pred: Prediction | None, cam_prior_cov=None,
                  half_height_std: dict[int, float] | None = None,
                  odometry: tuple[np.ndarray, np.ndarray] | None = None,
                  cut: set[int] | None = None) -> None:
        """Add frame t: its nodes (initial values), factors, and the first-frame gauge prior.

        ``pos_init`` holds one initial world position per track to create; ``boxes`` the
        observed boxes (pixels) of frame t, ``half_heights`` the height (m) of each one's
        projected point and ``half_height_std`` its uncertainty, which widens the row noise of
        the reprojection by ``fy * std / depth`` (depth from the initial values); ``pred`` the
        network's prediction (None for the first frame). ``cam_prior_cov`` (world axes) adds a
        prior on ``x_t`` at ``cam_init`` (the first frame, or a restart after a failure).
        ``odometry = (reading (3,), sigma (3,))`` adds the step t - 1 -> t's odometry factor
        (NaN ``dx, dy``: yaw only; all NaN: none) when frame t - 1 is in the window.
        ``cut``: the tracks whose box the image's bottom border cut, where that was judged on
        the boxes as the camera drew them (undistorted or levelled since); None: each box by
        :func:`clipped_bottom` against the image height.
        """
        cfg = self.cfg
        X = xkey(t)
        self._bt = None
        self.values.insert(X, gtsam.Pose2(*np.asarray(cam_init, dtype=np.float64)))
        self.tracks[t] = sorted(pos_init)
        self._track_sets[t] = set(pos_init)
        self._seen[t] = set(boxes)
        for n, p in pos_init.items():
            self.values.insert(pkey(t, n), np.asarray(p, dtype=np.float64))
        if cam_prior_cov is not None:
            yaw = float(cam_init[2])
            body = _world_to_body_cov(np.asarray(cam_prior_cov, dtype=np.float64), yaw)
            nm = gtsam.noiseModel.Gaussian.Covariance(body + np.eye(3) * cfg.gauge_sigma**2)
            self._add(gtsam.PriorFactorPose2(X, gtsam.Pose2(*cam_init), nm), (t,), live=False)
        for n, box in boxes.items():
            u0, v0, u1, v1 = np.asarray(box, dtype=np.float64).reshape(4).tolist()
            uv = np.array([0.5 * (u0 + u1), 0.5 * (v0 + v1)])  # geo.box_centre, in scalars
            h = half_heights[n]
            sigma_v = None
            cut_box = ((n in cut) if cut is not None
                       else self.image_h is not None and clipped_bottom(box, self.image_h))
            if cfg.reproject == "foot" and not cut_box:
                # the bottom edge alone: sqrt(2) the centre's noise
                uv, h = np.array([uv[0], box[3]]), 0.0
                sigma_v = FOOT_ROW_NOISE * cfg.pixel_sigma
            elif cut_box and head_instead(cfg.clipped_head, box, h, self.cam_h):
                # the top edge alone, through the head at twice the half height
                uv, h = np.array([uv[0], box[1]]), 2.0 * h
                sigma_v = FOOT_ROW_NOISE * cfg.pixel_sigma
                if half_height_std and n in pos_init:
                    sigma_v = self._height_row_sigma(sigma_v, 2.0 * half_height_std[n],
                                                     cam_init, pos_init[n])
            elif half_height_std and n in pos_init:
                sigma_v = self._height_row_sigma(cfg.pixel_sigma, half_height_std[n], cam_init,
                                                 pos_init[n])
            f = make_reprojection_factor(X, pkey(t, n), uv, self.K, self.cam_h, h,
                                         cfg.pixel_sigma, cfg.huber_k, cfg.min_depth,
                                         sigma_v_px=sigma_v)
            self._add(f, (t,))
        if odometry is not None and (t - 1) in self.tracks:
            self._add_odometry(t, *odometry)
        if pred is None or (t - 1) not in self.tracks:
            return
        Xp = xkey(t - 1)
        V, vs = None, 1.0
        if self.common_drift is not None:
            V, vs = self._common_drift_key(), self._common_drift_scale(pred)
        elif cfg.drift_sigma is not None and cfg.drift_mode == "graph":
            V = self._add_drift(t)
            if self.walk_clock == "network":
                vs = float(np.hypot(self.walk_floor, ego_step_std(pred.ego_cov)))
        D = np.diag(np.sqrt(np.broadcast_to(np.asarray(cfg.ego_scale, float), (3,))))
        empty = np.broadcast_to(np.asarray(cfg.ego_scale_empty, float), (3,))
        if not boxes and np.any(empty != 1.0):
            D = D @ np.diag(np.sqrt(empty))
        ego_cov = geo.ego_cov_to_tangent(pred.ego, D @ pred.ego_cov @ D)
        body = self.common_drift is not None and self.common_drift[2] == "body"
        mk_ego, mk_rel, mk_vel = ((make_ego_motion_body_drift_factor,
                                   make_relative_position_body_drift_factor,
                                   make_velocity_body_drift_factor) if body else
                                  (make_ego_motion_drift_factor,
                                   make_relative_position_drift_factor,
                                   make_velocity_drift_factor))
        if V is None:
            self._add(make_ego_motion_factor(Xp, X, pred.ego, ego_cov), (t - 1, t), live=False)
        else:
            self._add(mk_ego(Xp, X, V, pred.ego, ego_cov, vs), (t - 1, t))
        if cfg.cam_accel_sigma is not None and (t - 2) in self.tracks:
            self._add(make_camera_constant_velocity_factor(xkey(t - 2), Xp, X,
                                                           cfg.cam_accel_sigma), (t - 2, t - 1, t))
        rel_tracks = [n for n in pos_init if pred.active[n]]
        vel_tracks = [n for n in rel_tracks if self.has_node(t - 1, n)]
        if cfg.speed_prior is not None:
            sp = SpeedPrior(*cfg.speed_prior)
            if cfg.speed_on in ("camera", "both"):
                self._add(make_camera_speed_factor(Xp, X, sp), (t - 1, t))
            if cfg.speed_on in ("tracks", "both"):
                for n in vel_tracks:
                    self._add(make_point_speed_factor(pkey(t - 1, n), pkey(t, n), sp),
                              (t - 1, t))
        rel_k = cfg.rel_scale * correlation_inflation(cfg.rel_corr, len(rel_tracks))
        vel_k = cfg.vel_scale * correlation_inflation(cfg.vel_corr, len(vel_tracks))
        for n in rel_tracks:
            P = pkey(t, n)
            unseen = cfg.unseen_scale if n not in boxes else 1.0
            cov = pred.pos_cov[n] * (rel_k * unseen)
            if cfg.rel_anchor == "current":  # blind to the common motion: no drift term
                q, qcov = geo.relative_to_next(pred.ego, pred.pos[n], cov)
                self._add(make_relative_position_factor(X, P, q, qcov), (t,))
            else:
                self._add(make_relative_position_factor(Xp, P, pred.pos[n], cov) if V is None
                          else mk_rel(Xp, P, V, pred.pos[n], cov, vs), (t - 1, t))
            if not self.has_node(t - 1, n):
                continue
            if cfg.velocity_prior:
                Pp, cov = pkey(t - 1, n), pred.vel_cov[n] * (vel_k * unseen)
                self._add(make_velocity_factor(Xp, Pp, P, pred.vel[n], cov) if V is None else
                          mk_vel(Xp, Pp, P, V, pred.vel[n], cov, vs), (t - 1, t))
            if self.has_node(t - 2, n):
                cv = (pkey(t - 2, n), pkey(t - 1, n), P)
                self._add(make_constant_velocity_factor(*cv, cfg.accel_sigma),
                          (t - 2, t - 1, t), live=False, cv=cv)

    def add_point_prior(self, t: int, n: int, mean, cov) -> None:
        """A Gaussian prior on a track node (restarts after a failure)."""
        nm = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov, dtype=np.float64))
        self._add(gtsam.PriorFactorPoint2(pkey(t, n), np.asarray(mean, dtype=np.float64), nm),
                  (t,), live=False)

    def _height_row_sigma(self, sigma_px: float, height_std: float, cam_init, p_init) -> float:
        """A projected point's row noise (px): ``sigma_px`` and the row its height's
        uncertainty ``height_std`` (m) moves at the initial depth (floored at 0.5 m)."""
        depth = max(0.5, float(geo.transform_to(np.asarray(cam_init, float), p_init)[0]))
        return float(np.hypot(sigma_px, self.K[1, 1] * height_std / depth))

    def _add(self, factor, frames, live: bool = True, cv=None) -> None:
        self.factors.append(_Factor(factor, tuple(frames), live, cv))

    def graph(self) -> gtsam.NonlinearFactorGraph:
        g = gtsam.NonlinearFactorGraph()
        for f in self.factors:
            g.add(f.factor)
        return g


def correlation_inflation(corr: float, n: int) -> float:
    """``1 + corr (n - 1)``: the variance of the mean of ``n`` errors of equal variance and
    pairwise correlation ``corr``, over that of ``n`` independent ones (1 for ``n <= 1``)."""
    return 1.0 + float(corr) * max(int(n) - 1, 0)


def _world_to_body_cov(cov_world: np.ndarray, yaw: float) -> np.ndarray:
    B = np.eye(3)
    B[:2, :2] = geo.rot2(yaw)
    return B.T @ cov_world @ B
