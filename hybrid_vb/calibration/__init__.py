"""Calibrate the smoother's noise once, on validation data, and store it in the checkpoint.

- ``pixel_sigma``: robust spread of the box centres around the projections of the true
  half-height points (heights estimated from the boxes, as the smoother does), val part.
- ``accel_sigma``: RMS of the true second differences of the training trajectories.
- ``ego_scale`` / ``rel_scale`` / ``vel_scale``: one scale per learned-prior factor kind, fitted
  on the network's predictions made inside the hybrid rollout over the val part, so that 95 %
  of their NEES fall under the chi-square 95 % quantile of their dimension; then a small grid
  on val accuracy (dx + dt) chooses between those scales and 0.35 of them, and the
  acceleration noise among 1, 4 and 20 times the data's (20: the constant-velocity prior
  barely acts). The grid and the drift fit run on the val part rendered with the default
  camera and with two other cameras (800x600 at 100 deg, 1.0 m; 1920x1080 at 70 deg, 2.0 m),
  so the noise does not fit one lens and mount height only.
- ``drift_sigma``: the std of the unobservable common velocity of camera and crowd, by which
  every world-frame covariance of frame t grows ((t sigma)^2 I): found by bisection so that the
  hybrid rollout's pedestrian positions on the val part have in95 >= 0.93 with every val
  camera (inside DESIGN.md's 0.90-0.98 band). The drift is what makes world-frame errors
  grow; nothing else sets its size.
- ``rel_corr`` / ``vel_corr``: the correlation, across the tracks of one frame, of the
  network's whitened errors of relative position and velocity, measured on the val cameras
  (:func:`within_frame_correlation`; the errors share the network's ego-motion and state
  errors, so N such priors do not hold N independent pieces of information); the smoother
  widens each prior by ``1 + corr (N - 1)``. Whether it applies to none, the velocities, the
  relative positions or both is chosen by the worst camera (below), before the camera prior.
- ``cam_accel_sigma`` and ``feedback``, chosen together: the camera constant-velocity prior
  (a multiple of the RMS change of the training observers' frame-to-frame motion, or none) and
  whether the network reads the refined state or its own rollout state at the next frame. The
  criterion is the worst camera: the largest ratio refine-on / refine-off of val ``dx`` and
  ``dt`` over the three val cameras (:func:`worst_ratio`), so a setting that helps one camera
  and hurts another loses. The drift is fitted on the worst camera too (in95 >= 0.93 on
  each).

- the one-step protocol (ground-truth t-1 state) gets its own scales and grid, from the NEES
  of the one-step predictions (``smoother_one_step`` in the checkpoint): those predictions are
  far more accurate than the rollout's, and the rollout's inflated noise would under-use them.

``--only camera`` / ``one-step`` redo one part on a calibrated checkpoint,
keeping the rest.

The package, by job (every name is re-exported here, ``hybrid_vb.calibration.<name>``):

- ``noise.py``: the noise measured on data (pixel residuals, acceleration RMS of the tracks and
  of the camera, NEES of the network's predictions, the scales they give, the within-frame
  correlation);
- ``candidates.py``: the val-accuracy candidates (rollout and refine-off metrics, the worst
  camera ratio, the candidate runs in worker processes or on Ray, the grids, the choice of the
  correlation and of the camera prior with the feedback mode);
- ``drift.py``: the drift fit (residuals, in95 with the drift, the bisection);
- ``one_step.py``: the one-step protocol's own scales, grid and covariance scale;
- ``run.py``: :func:`calibrate` and :func:`calibrate_checkpoint`, the whole calibration;
- ``cli.py``: the command line (``python -m hybrid_vb.calibration``, ``__main__.py``).
"""

from __future__ import annotations

from .candidates import (
    CAMERA_PRIOR_GRID,
    CORRELATION_KINDS,
    FEEDBACK_MODES,
    GRID_ACCEL,
    GRID_SCALE,
    YAW_FREE,
    Groups,
    candidate_metrics,
    choose_camera_and_feedback,
    choose_correlation,
    refine_off_metrics,
    rollout_metrics,
    worst_ratio,
)
from .candidates import _camera_sigma as _camera_sigma
from .candidates import _mul as _mul
from .candidates import _pool_setup as _pool_setup
from .candidates import _pool_task as _pool_task
from .candidates import _score_candidate as _score_candidate
from .cli import main
from .drift import _bisect_drift as _bisect_drift
from .drift import drift_for_groups, drift_residuals, fit_drift, in95_with_drift
from .noise import (
    CHI2_95,
    MIN_PIXEL_SIGMA,
    accel_sigma,
    camera_accel_sigma,
    one_step_prediction_nees,
    pixel_residuals,
    prediction_nees,
    robust_std,
    scales_from_nees,
    within_frame_correlation,
)
from .noise import _add_correlation as _add_correlation
from .noise import _add_nees as _add_nees
from .noise import _nees1 as _nees1
from .noise import _rollout_predictions as _rollout_predictions
from .noise import _track_errors as _track_errors
from .one_step import calibrate_one_step, fit_cov_scale
from .run import (
    CALIBRATION_CAMERA_SEED,
    CALIBRATION_CAMERAS,
    ONE_STEP_PER_CAMERA,
    calibrate,
    calibrate_checkpoint,
    calibration_cameras,
)

# the private helpers (``from .x import _y as _y`` above) stay reachable as before, e.g.
# ``hybrid_vb.calibration._add_correlation``; the public names:
__all__ = [
    # noise
    "CHI2_95", "MIN_PIXEL_SIGMA", "accel_sigma", "camera_accel_sigma", "one_step_prediction_nees",
    "pixel_residuals", "prediction_nees", "robust_std", "scales_from_nees",
    "within_frame_correlation",
    # candidates
    "CAMERA_PRIOR_GRID", "CORRELATION_KINDS", "FEEDBACK_MODES", "GRID_ACCEL", "GRID_SCALE",
    "YAW_FREE", "Groups", "candidate_metrics", "choose_camera_and_feedback", "choose_correlation",
    "refine_off_metrics", "rollout_metrics", "worst_ratio",
    # drift
    "drift_for_groups", "drift_residuals", "fit_drift", "in95_with_drift",
    # one_step
    "calibrate_one_step", "fit_cov_scale",
    # run, cli
    "CALIBRATION_CAMERA_SEED", "CALIBRATION_CAMERAS", "ONE_STEP_PER_CAMERA", "calibrate",
    "calibrate_checkpoint", "calibration_cameras", "main",
]
