"""A checkpoint's network and calibrated smoother, ready to run on sequences: the engine of
``python -m hybrid_vb.smooth`` (:class:`Estimator`).

:meth:`Estimator.run` is the file path: unusable boxes dropped, the frame-rate rule planned,
the rollout fed frame by frame through the live :class:`~hybrid_vb.stream.OnlineEstimator`
(:mod:`hybrid_vb.feed`), the result expanded to one row per input frame, odometry baselines
added.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .errors import ConfigError, HybridVBError
from .sequence import Sequence
from .smoother_config import BATCH_SOLVES

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"
# the rollout a user runs: trained on its own rollouts too (train --bptt, docs/RESULTS.md),
# mirror-averaged at inference (ModelConfig.mirror_average, model/mirror.py)
DEFAULT_CHECKPOINT = CHECKPOINTS / "vb_r_all_noisy.pt"
# the paper's one-step protocol (true t - 1 state): the teacher-forced model, more accurate there
ONE_STEP_CHECKPOINT = CHECKPOINTS / "vb_i_all_noisy.pt"


def default_checkpoint(protocol: str = "rollout") -> Path:
    """The shipped checkpoint ``smooth`` uses for ``protocol`` ("rollout" or "one-step")."""
    return ONE_STEP_CHECKPOINT if protocol == "one-step" else DEFAULT_CHECKPOINT


def checkpoint_id(path: Path) -> str:
    """``"<file name>:<first 12 hex of its sha256>"``: which model wrote a result (its extra
    ``checkpoint``; ``smooth --skip-existing`` reuses a result only from the same one)."""
    import hashlib

    h = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]
    return f"{Path(path).name}:{h}"


def is_calibrated(calib: dict) -> bool:
    """Whether a checkpoint's calibration dict holds the smoother's (``calibration`` wrote
    it); without it the refined estimate runs on default noise."""
    return isinstance(calib, dict) and "smoother" in calib


def uncalibrated_note(path) -> str:
    """What ``smooth``, ``evaluate`` and the live API warn with for a checkpoint that is not
    calibrated (:func:`is_calibrated`)."""
    return (f"{path} carries no smoother calibration, so the refined estimate uses default "
            "noise and may be worse than the network alone; calibrate it: python -m "
            f"hybrid_vb.calibration {path}")


def centre_rule(checkpoint: Path, protocol: str) -> bool:
    """Whether the input rule's centre clause (FORMAT.md, "Unusable boxes") applies to a run of
    ``checkpoint`` under ``protocol``: yes unless the smoother calibration that protocol uses
    reprojects the feet (``reproject = "foot"``: a box centre above the horizon, a person
    taller than twice the camera height, is then no problem). Reads only the calibration; a
    file that is not a readable checkpoint gives True (the :class:`Estimator` names it)."""
    cfg = _calibrated_config(checkpoint, protocol)
    return True if cfg is None else cfg.reproject != "foot"


def calibrated_batch_solve(checkpoint: Path, protocol: str) -> str:
    """The batch solve a run of ``checkpoint`` under ``protocol`` takes without ``smooth
    --batch-solve`` (``SmootherConfig.batch_solve`` of its calibration): what ``smooth
    --skip-existing`` compares a result's recorded solve with. Reads only the calibration; a
    file that is not a readable checkpoint gives the config's default."""
    from .smoother import SmootherConfig

    cfg = _calibrated_config(checkpoint, protocol)
    return SmootherConfig.batch_solve if cfg is None else cfg.batch_solve


def calibrated_window(checkpoint: Path) -> int:
    """The smoother's window (keyframes) a rollout of ``checkpoint`` takes without ``smooth
    --window`` (``SmootherConfig.window`` of its calibration): what ``smooth --skip-existing``
    compares a result's recorded ``window`` with. Reads only the calibration; a file that is
    not a readable checkpoint gives the config's default."""
    from .smoother import SmootherConfig

    cfg = _calibrated_config(checkpoint, "rollout")
    return SmootherConfig.window if cfg is None else int(cfg.window)


def _calibrated_config(checkpoint: Path, protocol: str):
    """The :class:`~hybrid_vb.smoother.SmootherConfig` of ``checkpoint``'s calibration for
    ``protocol``, read without building the model; None for a file that is not a readable
    checkpoint with a calibration."""
    import warnings

    import torch

    from .smoother import SmootherConfig

    try:
        with warnings.catch_warnings():  # a bad file is named by the model's own load
            warnings.simplefilter("ignore")
            calib = torch.load(checkpoint, map_location="cpu", weights_only=True)["calibration"]
    except Exception:
        return None
    if not isinstance(calib, dict):
        return None
    try:  # a malformed calibration: None here, one line from the model's own load
        return SmootherConfig.from_dict(smoother_calibration(calib, protocol))
    except (AttributeError, TypeError, ValueError):
        return None


def smoother_calibration(calib: dict, protocol: str) -> dict:
    """The smoother settings a checkpoint's calibration holds for ``protocol``: the one-step
    protocol's own (far more accurate predictions) where stored, else the rollout's."""
    if protocol == "one-step" and "smoother_one_step" in calib:
        return calib["smoother_one_step"]
    return calib.get("smoother", {})


class Estimator:
    """A checkpoint's network and calibrated smoother, ready to run on sequences."""

    def __init__(self, checkpoint: Path | None = None, window: int | None = None,
                 odometry: bool = True, compare_odometry: bool = False,
                 speed_prior: str = "default", batch_solve: str | None = None,
                 robust_motion: str = "default", odometry_ramps: str = "fixed",
                 jump_gate: bool = False, name: str = "--checkpoint"):
        """``name``: the option the checkpoint came from, first in its errors. ``jump_gate``:
        a track id whose feet jump where no walk takes them is estimated as a new track
        (:mod:`hybrid_vb.id_jumps`; ``smooth --jump-gate on``)."""
        import torch

        from .model.checkpoint import load_checkpoint
        from .smoother import SmootherConfig

        torch.set_num_threads(1)
        path = checkpoint or DEFAULT_CHECKPOINT
        self.model, self.train_cfg, calib, self.meta = load_checkpoint(path, name=name)
        if not getattr(self.model, "predicts_camera", True):
            raise ConfigError(f"{name} {path}: a TransMotion model estimates no camera; "
                              "use a ViewBirdiformer checkpoint")
        self.smoother_cfg = SmootherConfig.from_dict(smoother_calibration(calib, "rollout"))
        self.one_step_cfg = SmootherConfig.from_dict(smoother_calibration(calib, "one-step"))
        if window is not None:
            if window < 2:
                raise ConfigError(f"--window must be >= 2, got {window}")
            self.smoother_cfg.window = window
            self.one_step_cfg.window = window
        # the absolute-motion prior (factors/speed_prior.py): "default" = in the batch graph
        # only (chosen on val), "on" = in the online window too, "off" = nowhere
        if speed_prior not in ("default", "on", "off"):
            raise ConfigError(f"--speed-prior must be default, on or off, got {speed_prior!r}")
        from .batch import BATCH_SPEED_ON, BATCH_SPEED_PRIOR

        if speed_prior == "on" and self.smoother_cfg.speed_prior is None:
            self.smoother_cfg = replace(self.smoother_cfg, speed_prior=BATCH_SPEED_PRIOR,
                                        speed_on=BATCH_SPEED_ON)
        self.batch_speed_prior = speed_prior != "off"
        # how the batch solves its graph (SmootherConfig.batch_solve); None: the calibration's
        if batch_solve is not None:
            if batch_solve not in BATCH_SOLVES:
                raise ConfigError(f"--batch-solve must be one of {', '.join(BATCH_SOLVES)}, "
                                  f"got {batch_solve!r}")
            self.smoother_cfg = replace(self.smoother_cfg, batch_solve=batch_solve)
        self.speed_prior = speed_prior
        # Huber's kernel on the batch's constant-velocity factors (smooth --robust-motion)
        from .robust_cv import robust_motion_config

        self.smoother_cfg = robust_motion_config(self.smoother_cfg, robust_motion)
        self.one_step_cfg = robust_motion_config(self.one_step_cfg, robust_motion)
        self.robust_motion = robust_motion
        # the odometry's drift ramps fixed or scaled by the file's stated sigma
        self.smoother_cfg = self.smoother_cfg.with_odometry_ramps(odometry_ramps)
        self.one_step_cfg = self.one_step_cfg.with_odometry_ramps(odometry_ramps)
        self.odometry_ramps = odometry_ramps
        if not isinstance(jump_gate, (bool, np.bool_)):
            raise ConfigError(f"jump_gate must be True or False, got {jump_gate!r}")
        self.jump_gate = bool(jump_gate)
        self.calibrated = is_calibrated(calib)
        #: what smooth and the live API warn with when the checkpoint is not calibrated
        self.uncalibrated_note = uncalibrated_note(path)
        self.path = path
        self.checkpoint_id = checkpoint_id(path)
        self.odometry = odometry  # use a sequence's odometry readings (FORMAT.md) when it has
        # then, on a sequence with ground truth, also the hybrid without them (for the table)
        self.compare_odometry = compare_odometry

    def centre_rule(self, protocol: str) -> bool:
        """Whether the input rule's centre clause applies (FORMAT.md, "Unusable boxes"):
        unless the smoother ``protocol`` uses reprojects the feet (:func:`centre_rule`)."""
        cfg = self.one_step_cfg if protocol == "one-step" else self.smoother_cfg
        return cfg.reproject != "foot"

    def run(self, seq: Sequence, protocol: str, refine: bool, progress=None,
            estimate: str = "online", where: str = "sequence"):
        """Estimate ``seq`` under ``protocol`` (``"rollout"``: from its own estimates, what a
        user gets; ``"one-step"``: from the true state of the frame before, needs ground
        truth), refined by the smoother or not (``refine``). Returns ``(Result,
        raw_seconds, refined_seconds)``: the result (:class:`hybrid_vb.result.Result`; its
        ``extras`` hold the keys beyond FORMAT.md's core, e.g. ``rel_positions``) and the
        seconds the network alone and the refined estimate took. ``estimate`` as
        :func:`hybrid_vb.hybrid.to_result`: ``"online"`` (the default here, the live API's),
        ``"smoothed"`` (fixed-lag) or ``"batch"`` (the whole walk in one graph: what ``smooth``
        gives a file by default; rollout, refine on).

        A sequence at another rate than the network's step is estimated on its keyframes and
        expanded to one row per input frame (:mod:`hybrid_vb.framerate`); a rate that cannot
        be served raises :class:`ConfigError` naming ``where``. Unusable boxes are dropped
        first (:func:`hybrid_vb.inputs.drop_unusable_boxes`, the centre clause as
        :meth:`centre_rule`; ``dropped_boxes`` (T, N) bool in
        the result's extras), a file with none usable refused (:class:`FormatError`);
        implausible odometry rows are not used, with a warning
        (:func:`hybrid_vb.stream_checks.gate_file_odometry`); the one-step protocol reads no
        odometry (its result has no ``odometry_*`` / ``no_odometry_*`` keys); an
        estimate that is not finite raises :class:`EstimationError`. ``progress(t)`` counts
        keyframes. The one-step protocol refuses (:class:`ConfigError`) an estimator built
        with ``jump_gate``, ``speed_prior="on"`` or ``odometry_ramps`` other than
        ``"fixed"``, which it has nothing to apply to."""
        from dataclasses import replace

        from .framerate import expand_result, plan_keyframes
        from .input_digest import KEY as DIGEST_KEY
        from .input_digest import input_digest
        from .inputs import drop_unusable_boxes
        from .odometry import dead_reckoning, place_on
        from .result import tidy_result
        from .stream_checks import gate_file_odometry

        if not isinstance(seq, Sequence):
            raise ConfigError(f"seq must be a Sequence (hybrid_vb.sequence.load_sequence(path) "
                              f"reads a file), got {type(seq).__name__}")
        if protocol not in ("rollout", "one-step"):
            raise ConfigError(f"protocol must be 'rollout' or 'one-step', got {protocol!r}")
        if not isinstance(refine, (bool, np.bool_)):
            raise ConfigError(f"refine must be True or False, got {refine!r}")
        if estimate not in ("online", "smoothed", "batch"):
            raise ConfigError(f"estimate must be 'online', 'smoothed' or 'batch', got "
                              f"{estimate!r}")
        if estimate != "online" and (protocol != "rollout" or not refine):
            raise ConfigError(f"estimate {estimate!r} needs protocol 'rollout' and refine "
                              f"True, got {protocol!r} and {bool(refine)}")
        if protocol == "one-step" and (self.jump_gate or self.speed_prior == "on"
                                       or self.odometry_ramps != "fixed"):
            raise ConfigError("jump_gate, speed_prior 'on' and odometry_ramps other than "
                              "'fixed' need protocol 'rollout' (the one-step protocol's "
                              "graph of three frames has no stream, window speed prior or "
                              "odometry factors); the result would record them as used")
        if protocol == "one-step" and not seq.has_ground_truth:
            raise ConfigError(f"{where}: the one-step protocol reads the true state of the "
                              "frame before: the sequence has no ground truth (gt_camera, "
                              "gt_positions)")
        has_odo = seq.odometry is not None and self.odometry
        if seq.odometry is not None and not self.odometry:
            seq = replace(seq, odometry=None, odometry_sigma=None)
        digest = input_digest(seq)  # of the inputs the run reads (odometry off: without it)
        if protocol == "one-step" and has_odo:
            # each frame starts from the true pose of the frame before: no reading enters the
            # estimate, so no dead-reckoning or without-odometry baseline either (a rollout
            # one scored one-step, and a second run equal to the first)
            has_odo = False
            seq = replace(seq, odometry=None, odometry_sigma=None)
        seq = gate_file_odometry(seq, where)  # implausible readings: none, with a warning
        usable, dropped = drop_unusable_boxes(seq, where=where,
                                              centre=self.centre_rule(protocol))
        kf = plan_keyframes(seq.dt, seq.T, where=where)
        res, took, t_raw, t_ref = self._estimate(usable, kf, protocol, refine, progress,
                                                 estimate)
        res = tidy_result(expand_result(res, took))
        _check_finite(res, where)
        if has_odo:
            # the baselines beside the hybrid: dead reckoning (the network's pedestrians seen
            # from it) and, when asked, the hybrid without the odometry
            cam = dead_reckoning(seq.odometry)
            res.extras["odometry_camera"] = cam
            res.extras["odometry_positions"] = place_on(res.raw_camera, res.raw_positions, cam)
            if refine and self.compare_odometry and seq.has_ground_truth:
                bare = replace(usable, odometry=None, odometry_sigma=None)
                other, took2 = self._estimate(bare, kf, protocol, True, None, estimate)[:2]
                other = tidy_result(expand_result(other, took2))
                for k in ("camera", "positions", "camera_cov", "positions_cov"):
                    res.extras[f"no_odometry_{k}"] = getattr(other, k)
        res.extras["dropped_boxes"] = dropped.mask
        res.extras["observed"] = usable.observed  # the usable boxes (export's CSV 'source')
        # what exports need without the input file: the clock, frame numbers, camera height
        res.extras["timestamps"] = np.arange(seq.T) * float(seq.dt)
        res.extras["camera_height"] = np.array(float(seq.camera_height))
        res.extras["speed_prior"] = np.array(self.speed_prior)
        res.extras["batch_solve"] = np.array(self.smoother_cfg.batch_solve)
        res.extras["robust_motion"] = np.array(self.robust_motion)
        res.extras["jump_gate"] = np.array("on" if self.jump_gate else "off")
        res.extras["odometry_ramps"] = np.array(self.odometry_ramps)
        if refine and protocol == "rollout":  # the one-step graph holds three frames, no window
            res.extras["window"] = np.array(int(self.smoother_cfg.window))
        res.extras["checkpoint"] = np.array(self.checkpoint_id)
        res.extras[DIGEST_KEY] = np.array(digest)
        if seq.frame_ids is not None:
            res.extras["frame_ids"] = np.asarray(seq.frame_ids, dtype=np.int64)
        return res, t_raw, t_ref

    def _estimate(self, seq: Sequence, kf, protocol: str, refine: bool, progress,
                  estimate: str):
        """``(result over the keyframes, keyframes, raw seconds, refined seconds)`` of the
        usable sequence ``seq`` with the keyframe plan ``kf``. The rollout goes frame by frame
        through :class:`hybrid_vb.stream.OnlineEstimator` (:func:`hybrid_vb.feed.run_file`):
        a file's result is what a live stream of its frames gives. A model that reads smoothed
        box tracks (which a stream cannot have) and the one-step protocol run on the
        keyframes as a whole."""
        from .framerate import keyframe_sequence

        if protocol == "rollout" and not self.train_cfg.smooth_states:
            from .feed import run_file

            return run_file(self, seq, kf, refine, estimate, progress)
        res, t_raw, t_ref = self._run(keyframe_sequence(seq, kf), protocol, refine, progress,
                                      estimate)
        return res, kf, t_raw, t_ref

    def _run(self, seq: Sequence, protocol: str, refine: bool, progress, estimate: str):
        from .cut_boxes import whole_sequence
        from .hybrid import run_one_step, run_rollout, to_result
        from .model.rollout import one_step, one_step_predictions, rollout_sequences

        smooth = self.train_cfg.smooth_states
        cfg = self.one_step_cfg if protocol == "one-step" else self.smoother_cfg
        if cfg.extend_cut:  # as the stream: boxes the bottom border cut made whole
            seq = whole_sequence(seq)
        t0 = time.perf_counter()
        if protocol == "one-step":
            preds = one_step_predictions(self.model, [seq], smooth)[0]
            raw = one_step(self.model, [seq], smooth)[0]
        else:
            raw = rollout_sequences(self.model, [seq], smooth)[0]
        t_raw = time.perf_counter() - t0
        refined = None
        t1 = time.perf_counter()
        if refine:
            if protocol == "one-step":
                refined = run_one_step(self.model, seq, self.one_step_cfg, smooth, preds)
            else:
                refined = run_rollout(self.model, seq, self.smoother_cfg, smooth,
                                      progress=progress, smoothed_cov=estimate == "smoothed",
                                      batch=estimate == "batch",
                                      batch_speed_prior=self.batch_speed_prior)
        t_ref = time.perf_counter() - t1
        return to_result(seq, refined, raw, protocol, estimate), t_raw, t_ref


class EstimationError(HybridVBError):
    """A sequence whose estimate could not be made finite (one line naming the file)."""


def _check_finite(res, where: str) -> None:
    """Raise :class:`EstimationError` (one line naming ``where``) unless every camera pose of
    ``res`` (refined and network alone) is finite; positions are NaN where not estimated."""
    for key in ("camera", "raw_camera"):
        v = np.asarray(getattr(res, key))
        bad = ~np.isfinite(v).all(-1)
        if bad.any():
            raise EstimationError(f"{where}: the estimate diverged ({key} not finite from frame "
                                  f"{int(np.argmax(bad))}); nothing written")
    for key in ("positions", "raw_positions"):
        if np.isinf(getattr(res, key)).any():
            raise EstimationError(f"{where}: the estimate diverged (infinite {key}); nothing "
                                  "written")
