"""The whole calibration: :func:`calibrate` (the noise, the grid, the correlation, the camera
prior with the feedback mode, the drift) on val sequences, and :func:`calibrate_checkpoint`,
which renders a checkpoint's val part with the calibration cameras, runs it (or one part with
``only``) and stores the result in the checkpoint."""

from __future__ import annotations

import numpy as np

from ..errors import HybridVBError
from ..sequence import Sequence
from ..smoother import SmootherConfig
from .candidates import (
    GRID_ACCEL,
    GRID_SCALE,
    Groups,
    _mul,
    choose_camera_and_feedback,
    choose_correlation,
    refine_off_metrics,
    rollout_metrics,
)
from .drift import fit_drift, fit_yaw_drift
from .noise import (
    MIN_PIXEL_SIGMA,
    accel_sigma,
    camera_accel_sigma,
    pixel_residuals,
    prediction_nees,
    robust_std,
    scales_from_nees,
)
from .one_step import calibrate_one_step

# the val part is rendered with the default camera and, for the grid and the drift fit, also
# with two others (never the held-out check's), so the noise suits more than one camera
CALIBRATION_CAMERAS = ((800, 600, 100.0, 1.0), (1920, 1080, 70.0, 2.0))
ONE_STEP_PER_CAMERA = 40
#: the draw of ``--cameras K`` (data.render.random_cameras): apart from every other draw (val
#: checks 7 and 8, training 1000 and 1001, held-out checks 2026 and 2027)
CALIBRATION_CAMERA_SEED = 3000
#: the config fields the val part is rendered from: a checkpoint without them is refused (a
#: default, hotel/intra/noisy, would calibrate it on another scene's data without a word)
RENDERS_FROM = ("scene", "split", "condition")
#: why a TransMotion checkpoint is refused (it estimates no camera)
NOT_A_SMOOTHER_MODEL = ("a TransMotion checkpoint, which estimates no camera; only "
                        "ViewBirdiformer checkpoints drive the smoother")


def calibration_cameras(cameras: int = 0, seed: int = CALIBRATION_CAMERA_SEED) -> list:
    """The cameras the val part is rendered with beside the default one: the two fixed
    :data:`CALIBRATION_CAMERAS` (``cameras=0``) or ``cameras`` random ones drawn from
    ``seed`` (height 0.8-2.2 m, HFOV 60-130 deg, four image sizes). A list of
    :class:`~hybrid_vb.data.render.CameraConfig`."""
    from ..data.render import CameraConfig, random_cameras

    if cameras < 0:
        raise ValueError(f"cameras must be >= 0, got {cameras}")
    if cameras == 0:
        return [CameraConfig(w, h, fov, ch) for w, h, fov, ch in CALIBRATION_CAMERAS]
    return random_cameras(cameras, seed)


def calibrate(model, val_seqs: list[Sequence], train_seqs: list[Sequence],
              base: SmootherConfig | None = None, smooth_states: bool = False,
              passes: int = 1, log=print, groups: Groups | None = None, jobs: int = 1,
              drift_mode: str = "network") -> tuple[SmootherConfig, dict]:
    """Fit the smoother's noise on validation data (``groups``: the val part per camera,
    default ``val_seqs`` alone, for the grid, the camera prior, the feedback and the drift;
    ``drift_mode``: the drift ramp, :func:`~hybrid_vb.calibration.drift.fit_drift`).
    Returns the config and a report."""
    groups = groups or [("default", val_seqs)]
    grid_seqs = [s for _, seqs in groups for s in seqs]

    cfg = SmootherConfig(**(base.to_dict() if base else {}))
    r = pixel_residuals(val_seqs)
    cfg.pixel_sigma = max(MIN_PIXEL_SIGMA, robust_std(r))
    accel = accel_sigma(train_seqs)
    cfg.accel_sigma = accel
    cfg.drift_sigma, cfg.drift_mode = None, "covariance"
    report = {"pixel_sigma": cfg.pixel_sigma, "accel_sigma_data": accel, "passes": [],
              "grid": []}
    attrs = {"ego": "ego_scale", "rel": "rel_scale", "vel": "vel_scale"}
    for _ in range(passes):
        scales_from_nees(cfg, prediction_nees(model, val_seqs, cfg, smooth_states))
        report["passes"].append({k: getattr(cfg, a) for k, a in attrs.items()})
        ego = "/".join(f"{x:.2f}" for x in np.broadcast_to(cfg.ego_scale, (3,)))
        log(f"calibration: pixel {cfg.pixel_sigma:.3f} px, accel {accel:.3f} m, NEES scales "
            f"ego {ego} rel {cfg.rel_scale:.2f} vel {cfg.vel_scale:.2f}")
    # the 95 % quantile guards the tails; a grid on val accuracy picks how much of it to keep,
    # and how stiff the constant-velocity prior is (true tracks are smoother than estimates)
    best = None
    for mult in GRID_SCALE:
        for am in GRID_ACCEL:
            trial = SmootherConfig(**{**cfg.to_dict(), "accel_sigma": accel * am,
                                      **{a: _mul(getattr(cfg, a), mult) for a in attrs.values()}})
            m = rollout_metrics(model, grid_seqs, trial, smooth_states)
            score = m["dx"] + m["dt"]
            report["grid"].append({"scale_mult": mult, "accel_mult": am, "dx": m["dx"],
                                   "dt": m["dt"]})
            log(f"  scales x{mult}, accel x{am}: val dx {m['dx']:.3f} dt {m['dt']:.3f}")
            if best is None or score < best[0]:
                best = (score, trial)
    cfg = best[1]
    off = refine_off_metrics(model, groups, smooth_states)
    cfg.rel_corr, cfg.vel_corr, report["correlation"] = choose_correlation(
        model, groups, cfg, smooth_states, log=log, jobs=jobs, off=off)
    cfg.cam_accel_sigma, cfg.feedback, report["camera_prior"] = choose_camera_and_feedback(
        model, groups, cfg, camera_accel_sigma(train_seqs), smooth_states, log=log, jobs=jobs,
        off=off)
    cfg.drift_sigma, report["drift"] = fit_drift(model, groups, cfg, smooth_states, log=log,
                                                 mode=drift_mode, jobs=jobs)
    cfg.drift_mode = drift_mode
    cfg.yaw_drift_sigma, report["yaw_drift"] = fit_yaw_drift(model, groups, cfg, smooth_states,
                                                             log=log, jobs=jobs)
    return cfg, report


def calibrate_checkpoint(path, max_sequences: int | None = None, log=print,
                         only: str | None = None, jobs: int = 1, cameras: int = 0,
                         camera_seed: int = CALIBRATION_CAMERA_SEED,
                         drift_mode: str = "network") -> dict:
    """Calibrate a ViewBirdiformer checkpoint on its own val part and store the result in it
    (``only="camera"``: keep its scales, re-choose the within-frame correlation, then the
    camera prior and the feedback mode together, and re-fit the drift; ``only="drift"``:
    keep everything else, re-fit the drift ramp ``drift_mode`` (and the yaw's);
    ``only="yaw-drift"``: the camera yaw's drift term alone; ``only="one-step"``: keep
    the rollout calibration, redo the one-step protocol's). ``max_sequences`` per val
    camera (None or 0: all); ``jobs``: worker processes for the val-accuracy candidates;
    ``cameras`` / ``camera_seed``: the other val cameras (:func:`calibration_cameras`)."""
    from ..data.render import RenderConfig
    from ..model.checkpoint import load_checkpoint, save_checkpoint
    from ..train_data import split_sequences

    model, tcfg, calib, meta = load_checkpoint(path, name="", require=RENDERS_FROM)
    if not getattr(model, "predicts_camera", True):
        raise ValueError(f"{path}: {NOT_A_SMOOTHER_MODEL}")

    def subset(seqs, k):
        return seqs[::max(1, len(seqs) // k)][:k] if k else seqs

    val = subset(split_sequences(tcfg.scene, tcfg.split, "val", tcfg.condition), max_sequences)
    # every camera gets as many sequences: the worst camera decides, so each camera's
    # figures need the same precision
    k_other = max_sequences or None
    groups = [("default camera", val)]
    for cam in calibration_cameras(cameras, camera_seed):
        rc = RenderConfig(camera=cam, condition=tcfg.condition)
        groups.append((f"{cam.image_width}x{cam.image_height} {cam.hfov_deg:.3g} deg "
                       f"{cam.camera_height:.3g} m",
                       subset(split_sequences(tcfg.scene, tcfg.split, "val", tcfg.condition,
                                              render=rc), k_other)))
    # the one-step part's grid runs on at most ONE_STEP_PER_CAMERA sequences per camera
    val_cams = [s for _, seqs in groups
                for s in subset(seqs, min(max_sequences or ONE_STEP_PER_CAMERA,
                                          ONE_STEP_PER_CAMERA))]
    if only is not None:
        if "smoother" not in calib:
            raise ValueError(f"{path}: no calibration to keep; calibrate it fully first")
        cfg = SmootherConfig.from_dict(calib["smoother"])
        report = dict(calib.get("report", {}))
    if only == "camera":
        old_prior = cfg.cam_accel_sigma
        train = split_sequences(tcfg.scene, tcfg.split, "train", tcfg.condition)
        off = refine_off_metrics(model, groups, tcfg.smooth_states)
        cfg.rel_corr, cfg.vel_corr, report["correlation"] = choose_correlation(
            model, groups, cfg, tcfg.smooth_states, log=log, jobs=jobs, off=off)
        cfg.cam_accel_sigma, cfg.feedback, report["camera_prior"] = \
            choose_camera_and_feedback(model, groups, cfg, camera_accel_sigma(train),
                                       tcfg.smooth_states, log=log, jobs=jobs, off=off)
        report.pop("feedback", None)
        report["selection_sequences"] = [len(seqs) for _, seqs in groups]
    if only in ("camera", "drift"):
        if only == "drift" and "drift" in report:  # what it replaces, for the record
            report["drift_previous"] = {**report["drift"], "sigma": cfg.drift_sigma,
                                        "mode": cfg.drift_mode}
        cfg.drift_sigma, report["drift"] = fit_drift(model, groups, cfg, tcfg.smooth_states,
                                                     log=log, mode=drift_mode, jobs=jobs)
        cfg.drift_mode = drift_mode
    if only in ("camera", "drift", "yaw-drift"):
        if "yaw_drift" in report:
            report["yaw_drift_previous"] = {**report["yaw_drift"],
                                            "sigma": cfg.yaw_drift_sigma}
        cfg.yaw_drift_sigma, report["yaw_drift"] = fit_yaw_drift(
            model, groups, cfg, tcfg.smooth_states, log=log, jobs=jobs)
    elif only is None:
        calib = {}
        train = split_sequences(tcfg.scene, tcfg.split, "train", tcfg.condition)
        cfg, report = calibrate(model, val, train, smooth_states=tcfg.smooth_states, log=log,
                                groups=groups, jobs=jobs, drift_mode=drift_mode)
    # the one-step part reads the camera prior only (as one of its grid's candidates)
    if only in (None, "one-step") or (only == "camera" and cfg.cam_accel_sigma != old_prior):
        accel = report.get("accel_sigma_data") if only else None
        if accel is None:
            accel = accel_sigma(split_sequences(tcfg.scene, tcfg.split, "train",
                                                tcfg.condition))
        cfg1, report["one_step"] = calibrate_one_step(model, val_cams, cfg, accel,
                                                      tcfg.smooth_states, log=log)
        calib["smoother_one_step"] = cfg1.to_dict()
    where = {"fitted_on": f"{tcfg.scene}/{tcfg.split}/val/{tcfg.condition}",
             "val_sequences": len(val), "cameras": [name for name, _ in groups]}
    if only is not None and "cameras" in calib:  # the main fit's record stays; this part's
        report[f"{only}_fitted_on"] = where  # data is recorded beside it
        where = {}
    calib = {**calib, "smoother": cfg.to_dict(), "report": report, **where}
    try:
        save_checkpoint(path, model, tcfg, calibration=calib, meta=meta)
    except OSError as exc:  # a full disk: atomic, the file is as it was; the work is not lost
        raise NotSaved(path, calib, exc.strerror or type(exc).__name__) from None
    return calib


class NotSaved(HybridVBError):
    """The calibration of ``path`` was fitted but could not be written into it (the file is
    as it was): ``calibration`` holds what was fitted, for the caller to print."""

    def __init__(self, path, calibration: dict, why: str):
        super().__init__(f"{path}: cannot be written ({why}); the checkpoint is unchanged")
        self.path, self.calibration = path, calibration
