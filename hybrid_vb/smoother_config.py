"""Typed configuration and data of the window smoother (:mod:`hybrid_vb.smoother`):
:class:`SmootherConfig` (calibrated, saved in checkpoints), the network's :class:`Prediction`
for one frame and the window's :class:`Estimate` of one frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import smoother_odometry
from .smoother_odometry import ODOMETRY_RAMP_REF, ODOMETRY_RAMPS  # noqa: F401 (re-exported)

#: the batch's solves (``SmootherConfig.batch_solve``, ``smooth --batch-solve``)
BATCH_SOLVES = ("gn", "best", "stop", "guarded")
#: the choices of ``smooth --robust-motion`` (:func:`hybrid_vb.robust_cv.robust_motion_config`)
ROBUST_MOTIONS = ("default", "on", "off")


@dataclass
class SmootherConfig:
    """Noise scales are calibrated (``hybrid_vb.calibration``) and stored in checkpoints."""

    window: int = 10  # frames kept in the graph
    pixel_sigma: float = 1.0  # px, box-centre noise of the reprojection factors
    huber_k: float | None = 2.0  # Huber threshold in sigmas (None: Gaussian)
    accel_sigma: float = 0.1  # m per step^2, constant-velocity factor
    # multiplies the network's ego-motion covariance, per axis [dx, dy, dyaw] (a scalar scales
    # all three): D C D with D = diag(sqrt(scale))
    ego_scale: float | tuple[float, float, float] = 1.0
    rel_scale: float = 1.0  # ... its relative-position covariance
    vel_scale: float = 1.0  # ... its velocity covariance
    # within-frame correlation of the network's errors across tracks (calibrated, measured on
    # val): each of a frame's N relative-position / velocity priors is widened by
    # 1 + corr (N - 1), the variance factor of the mean of N equicorrelated errors, so that
    # together they count for their common part once, not N times (0: independent)
    rel_corr: float = 0.0
    vel_corr: float = 0.0
    velocity_prior: bool = True  # add the velocity factors
    # the camera the network's relative positions are held against: "previous" (its own
    # frame, t - 1: each prior also says how far the camera moved, the network's common
    # velocity once per track) or "current" (camera t: the prediction composed with the
    # network's ego-motion, T^-1 p, covariance rotated; blind to the common velocity like a
    # box, which the ego-motion factor then states once). A graph holding the drift as a
    # variable (drift_mode "graph", batch_drift "graph" / "walk") then gives it to the
    # ego-motion and velocity priors only: these priors do not see it
    rel_anchor: str = "previous"
    # multiplies once more the relative-position and velocity covariances of a track with no
    # box at the frame (the network's extrapolation of a track out of view); 1: as any track
    unseen_scale: float = 1.0
    max_iters: int = 2  # Gauss-Newton iterations per frame (the start is the network's)
    step_tol: float = 1e-3  # stop when no step entry exceeds this (m, rad)
    # where the newest frame's joint marginal (its reported covariances) is read. False (the
    # shipped reads, which the calibrated read-out scales were fitted on): from the root
    # clique of the last Gauss-Newton elimination when one root clique holds all of frame t's
    # nodes, i.e. the linearisation point before the last step; otherwise (and after damped
    # steps) the graph linearised at the final values. True: always at the final values, the
    # values the estimate reports (gtsam.Marginals of the window there; a few ms more a frame
    # where the root clique would have served). An option: adopting it needs a recalibration
    # (smoother_solve.SolveMixin._joint_cov, its cov_read says which point served)
    cov_at_final: bool = False
    relin_frames: int | None = 2  # freeze factors older than this many frames (None: never)
    gauge_sigma: float = 1e-6  # prior on the first camera (m, rad)
    min_depth: float = 0.1  # cheirality guard of the reprojection factor, m
    # common-velocity drift: the one velocity by which camera and crowd may be off together,
    # unobservable from boxes (None: not modelled). "covariance": the estimate is left alone
    # and frame t's world-frame covariances grow by (t sigma)^2 I, sigma in m per step;
    # "network": the same, by (sigma S_t)^2 I with S_t the network's planar ego-motion std
    # summed over the steps up to t (sigma unitless; records.drift_variance); "graph": a
    # drift variable V in the learned-prior factors (factors/drift.py), std sigma m per step,
    # random walk drift_walk per step
    drift_sigma: float | None = None
    drift_mode: str = "covariance"
    # which point of a box the reprojection factor uses: "centre" (the half-height point at the
    # track's estimated height) or "foot" (the bottom centre, on the ground: needs no height)
    reproject: str = "centre"
    # a box the image's bottom border may have cut (smoother.clipped_bottom), whose bottom is
    # no foot: "never" = its centre through the half-height point (as before); "above" = its
    # top edge through the head (the track's full height) where the half-height point is not
    # below the camera (camera_height <= h: no depth puts that point's image at a cut box's
    # centre, which lies below the horizon, and the factor pushes the track away; cameras
    # lower than a person's half height); "nearer" = the same where the head's height is
    # further from the camera's than the half-height's (camera_height < 1.5 h: its row moves
    # more per metre of depth). A box cut at the top too keeps its centre. "above" is the
    # default since session 26 (a degenerate factor: no val or README file has such a box;
    # docs/RESULTS.md, "A cut box on a low camera")
    clipped_head: str = "above"
    # such a box made whole for the network and the factors (cut_boxes.TrackAspects: its
    # bottom where the track's box shape puts it; still no foot, no height sample). With boxes
    # clipped to the image as a detector's, the camera's error 1.32 -> 1.20 m on val, 2.14 ->
    # 1.76 m held out (docs/RESULTS.md, "A box the bottom border cut, made whole"); False: the
    # cut box as is
    extend_cut: bool = True
    drift_walk: float = 0.01
    # what the network reads as the t-1 state at t: "refined" (the smoother's estimate of t-1,
    # the paper's loop) or "network" (its own rollout state: the smoother then refines beside
    # an unchanged network rollout, and its errors never feed back). Calibration picks one on
    # val accuracy; the network's predictions are the factors either way
    feedback: str = "refined"
    # one-step protocol: factor on the reported covariances (calibrated; 1 for the rollout,
    # whose drift term does that job)
    cov_scale: float = 1.0
    # camera constant-velocity prior (factors/camera_motion.py): std of the step-to-step change
    # of the camera's motion [forward m, left m, yaw rad] per step (None: off); calibrated
    # from the training observers' trajectories
    cam_accel_sigma: tuple[float, float, float] | None = None
    # multiplies the ego-motion covariance once more on a frame where nobody is in view (the
    # network's step is then a guess from its state: val rms 0.23 m forward against 0.08 with
    # ten people); per axis [dx, dy, dyaw] like ego_scale, or a scalar; 1: the same as any frame
    ego_scale_empty: float | tuple[float, float, float] = 1.0
    # absolute-motion prior (factors/speed_prior.py): how fast people walk, a max-mixture of
    # standing and walking on each agent's step, ``(w_stand, sigma_stand, mu_walk,
    # sigma_walk)`` in metres per step (None: off); ``speed_on`` = "tracks", "camera" or "both"
    speed_prior: tuple[float, float, float, float] | None = None
    speed_on: str = "both"
    # with full odometry readings (FORMAT.md), which hold the scale the network's absolute
    # motions only guess (measured on val, scripts/val_odometry.py): the network's ego-motion
    # and velocity factors are left out unless asked (their errors are common-velocity ones,
    # correlated over time), its relative-position factors widened by odometry_rel_mult, and
    # the drift ramp's std in "covariance" mode is odometry_drift_sigma (m per step; None: the
    # graph's own marginals only)
    odometry_network_ego: bool = False
    odometry_velocity_prior: bool = False
    odometry_rel_mult: float = 10.0
    # ... and its relative-position factors held against the previous camera whatever
    # rel_anchor says: with the network's ego-motion factor off they are the crowd's only
    # statement of the camera's step (val, wheel: "current" made dx x1.42, dt x1.10;
    # docs/RESULTS.md, session 14)
    odometry_rel_anchor: str = "previous"
    # ... and the pedestrians' constant-velocity prior's std (m per step^2; None: accel_sigma):
    # the shipped calibration keeps the value the wheel path was chosen and checked with when
    # accel_sigma was tightened for the files without odometry (docs/RESULTS.md, session 15)
    odometry_accel_sigma: float | None = None
    odometry_drift_sigma: float | None = 0.015
    # a yaw-bias variable in the odometry factors (rad per step, its prior std; None: none):
    # the readings' yaw = truth + bias, the bias estimated from the boxes over the sequence
    odometry_bias_sigma: float | None = None
    # the camera yaw's drift term (records.yaw_drift_variance): frame t's yaw variance grows
    # by (sigma Y_t)^2, Y_t the network's yaw std summed over the steps up to t (sigma
    # unitless; None: none, the graph's own marginal)
    yaw_drift_sigma: float | None = None
    # ... on a step with a full odometry reading (wheel) / a yaw-only one (gyroscope), the yaw
    # drift grows by this many rad instead (a reading's yaw bias persists; None: the
    # network's clock); chosen on val (scripts/val_odometry.py, yaw in95 0.95)
    odometry_yaw_drift_sigma: float | None = 0.0025
    gyro_yaw_drift_sigma: float | None = 0.006
    # where set (ODOMETRY_RAMP_REF: the stated sigma [m, rad] per step the three ramps above
    # were chosen at), a sequence's ramps scale by its own stated sigma over it
    # (odometry_ramp_ratio): a sensor that states twice the noise drifts twice as fast. An
    # option (smooth --odometry-ramps scaled / yaw; session 22: chosen on val, each held-out
    # rule failed on one scene by 0.003, docs/RESULTS.md). None: the ramps as set
    odometry_ramp_ref: tuple[float, float] | None = None
    # ... the position's ramp too (False: only the yaw's is scaled; smooth --odometry-ramps yaw)
    odometry_ramp_position: bool = True
    # the batch estimate's covariances (hybrid_vb.batch): "ramp" = its graph's marginals plus
    # the drift ramp above; "graph" = the marginals of the same graph with the common
    # velocity held in it as one variable V of the whole sequence (std drift_sigma; each
    # step's learned priors carry scale * V, scale = that step's network ego-motion std in
    # drift_mode "network", 1 in "covariance"), so that what pins it (the speed prior, the
    # motion priors) narrows the drift and nothing is added. Files with full odometry keep
    # the ramp (its drift is the odometry's own). batch_drift_sigma: V's std in m per step
    # with scale 1 on every step instead (None: drift_sigma and its clock);
    # batch_drift_speed_scale widens the speed prior's stds in that covariance graph only
    # batch_drift_frame: V in the world ("world") or in each step's previous camera ("body":
    # a forward-speed error stays forward when the camera turns; factors/drift.py)
    # "walk" = the marginals of the same graph with the drift velocity a random walk V_t
    # (drift_mode "graph"'s variables: prior std batch_drift_sigma, or drift_sigma where that
    # is None, m per step; batch_drift_walk per step; with batch_drift_walk_clock "network"
    # both are unitless, times each step's network ego-motion std, or times hypot(
    # batch_drift_walk_floor, that std) with a floor in m), the estimate the batch's
    # the batch's tracks out of view: their covariances (world and relative to the camera)
    # grow by (sigma k)^2 I, k the frames to the track's nearest box (m per frame; None: none).
    # The batch graph is too sure of where a track went between or after its boxes (val
    # out-of-view in95 0.83 without; chosen on val with 16 random cameras, docs/RESULTS.md)
    batch_unseen_sigma: float | None = 0.166
    # the tracks with a box at the frame: their reported covariances (world and relative to
    # the camera) gain a variance along the camera's viewing ray of (a r x / (fy h))^2, r the
    # estimated range and x its forward depth (m), fy (px), h the camera height (m): a foot
    # point's ground distance moves by x^2 / (fy h) per pixel of its row, and far away the
    # error grows faster than the linearised reprojection factor says (smoother_solve.
    # range_variance). a in px, 0: none. Covariances only: no estimate changes, except with
    # feedback="refined" (the network reads the relative covariances' size) and where a
    # restart after a failed frame takes a reported covariance as its prior
    rel_range_px: float = 0.0
    # the relative covariance of a track with a box at the frame is first multiplied by this
    # (1: none): near the camera the graph's marginal is the foot row's modelled noise
    # (FOOT_ROW_NOISE x pixel_sigma, 1.13 px for the shipped model against the boxes' 1 px),
    # wider than the errors; the range term then adds what far tracks lack. Relative
    # covariances only (not the world ones); no estimate changes, except with
    # feedback="refined" (as rel_range_px)
    rel_seen_scale: float = 1.0
    # whether the range term (rel_range_px) also goes into the world covariances of the seen
    # tracks (True) or into their relative ones only (False: the world covariances stay the
    # graph's own marginals, and so does the prior a restart after a failed frame takes)
    rel_range_world: bool = True
    # the batch's reads (smooth's default estimate) take these for rel_seen_scale and
    # rel_range_px where set (None: the same as the online estimate's): the batch's seen tracks
    # are surer than the online window's, of errors a quarter smaller, and too sure far away
    # (options: fitted on val, they widened held-out bands past 0.98; docs/RESULTS.md, session 25)
    batch_rel_seen_scale: float | None = None
    batch_rel_range_px: float | None = None
    # the relative covariance of a track without a box at the frame is multiplied by this in
    # the window's reads (online, fixed-lag; 1: none): its constant-velocity extrapolation is
    # surer than its errors. Relative covariances only; not the batch's reads, which widen
    # their own (batch_unseen_sigma); no estimate changes, except with feedback="refined"
    rel_unseen_scale: float = 1.0
    # ... with full odometry readings (with_full_odometry applies them; None: rel_seen_scale as
    # it is and rel_unseen_scale 1): the window's reads (online, fixed-lag) of the seen tracks
    # and of those out of view, whose relative covariances the wheel leaves wide (val, online:
    # in view 0.978, out of view 0.997); the batch's reads keep the ones without odometry
    odometry_rel_seen_scale: float | None = None
    odometry_rel_unseen_scale: float | None = None
    batch_drift: str = "ramp"
    batch_drift_frame: str = "world"
    batch_drift_sigma: float | None = None
    batch_drift_speed_scale: float = 1.0
    batch_drift_walk: float = 0.01
    batch_drift_walk_clock: str = "steps"
    batch_drift_walk_floor: float = 0.0
    # the batch's one solve: "gn" (Gauss-Newton, BATCH_ITERS steps, the error checked only at
    # the end), "best" (the same iterates, the error checked at each, the lowest kept),
    # "stop" (the error checked after every step; the best iterate kept at the first rise) or
    # "guarded" (as "stop", then damped Levenberg-Marquardt steps from the best iterate). On
    # a long walk whose carrier stands plain Gauss-Newton can oscillate with growing steps and
    # stop far above the optimum (docs/RESULTS.md, sessions 16-18)
    batch_solve: str = "gn"  # one of BATCH_SOLVES
    # the batch's stationary pass (hybrid_vb/stationary.py): after its solve, a track's step
    # whose straight line over its box frames within w frames is slower than `speed` m per step
    # gets a zero-velocity factor of std `sigma` m per step, and the graph is solved again;
    # (w, speed, sigma), None: off
    batch_stationary: tuple[int, float, float] | None = None
    # ... with full odometry readings (with_full_odometry applies it; None: batch_stationary
    # as it is). Off: (8, 0.02, 0.01) was chosen on val (wheel: dx x0.92 / x0.96, dt x0.98)
    # and failed its held-out rule (above 1 on three scenes of five, by at most 0.7 %;
    # docs/RESULTS.md, "The batch's stationary pass", session 19)
    odometry_batch_stationary: tuple[int, float, float] | None = None
    # the batch's constant-velocity factors made robust (hybrid_vb/robust_cv.py): after the
    # solve, each factor's std set to Huber's iteratively reweighted one at the solution, base
    # std `sigma` (m per step^2) and threshold `k` sigmas, and the graph solved again, `passes`
    # times; (sigma, k, passes), None: off
    batch_accel_huber: tuple[float, float, int] | None = None
    # ... with full odometry readings (with_full_odometry applies it; None: batch_accel_huber as
    # it is). (0.05, 1.5, 2) chosen on val, wheel (docs/RESULTS.md, "The batch's constant-velocity
    # factors under Huber's kernel", session 20)
    odometry_batch_accel_huber: tuple[float, float, int] | None = (0.05, 1.5, 2)
    # the Huber pass's base std taken from the sequence itself (robust_cv.cv_residual_scale:
    # the CV residuals' median at the current solution, as a per-axis std), kept between this
    # floor and the pass's sigma, re-estimated before every pass; None: the pass's sigma as set
    batch_accel_huber_floor: float | None = None

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)

    def with_full_odometry(self) -> SmootherConfig:
        """:func:`hybrid_vb.smoother_odometry.with_full_odometry`: the ``odometry_*`` fields
        applied, for a sequence with full odometry readings."""
        return smoother_odometry.with_full_odometry(self)

    def odometry_ramp_ratio(self, sigma) -> tuple[float, float]:
        """:func:`hybrid_vb.smoother_odometry.odometry_ramp_ratio`: ``(position, yaw)``
        factors on the odometry's drift ramps for a reading of stated ``sigma`` (3,)."""
        return smoother_odometry.odometry_ramp_ratio(self, sigma)

    def with_odometry_ramps(self, choice: str) -> SmootherConfig:
        """:func:`hybrid_vb.smoother_odometry.with_odometry_ramps` (``smooth
        --odometry-ramps``: "fixed", "yaw" or "scaled")."""
        return smoother_odometry.with_odometry_ramps(self, choice)

    @classmethod
    def from_dict(cls, d: dict) -> SmootherConfig:
        from dataclasses import fields

        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


@dataclass
class Prediction:
    """The network's outputs for frame t (numpy), in the camera frame of t - 1.

    ego (3,), ego_cov (3, 3) (of the plain vector ``[dx, dy, dyaw]``; converted to the Pose2
    tangent for the factor); pos / vel (N, 2), pos_cov / vel_cov (N, 2, 2); active (N,) bool.
    """

    ego: np.ndarray
    ego_cov: np.ndarray
    pos: np.ndarray
    pos_cov: np.ndarray
    vel: np.ndarray
    vel_cov: np.ndarray
    active: np.ndarray


@dataclass
class Estimate:
    """The window's estimate of one frame, world frame, covariances in world axes."""

    cam: np.ndarray  # (3,)
    cam_cov: np.ndarray  # (3, 3)
    pos: dict[int, np.ndarray] = field(default_factory=dict)  # track -> (2,)
    pos_cov: dict[int, np.ndarray] = field(default_factory=dict)  # track -> (2, 2)
    rel_cov: dict[int, np.ndarray] = field(default_factory=dict)  # w.r.t. the camera, its axes
    # track -> what the batch's read added to its pos_cov and rel_cov, times I (m^2; a track
    # without a box at the frame: hybrid_vb.batch.widen_unseen); absent: nothing added
    unseen_var: dict[int, float] = field(default_factory=dict)
