"""What :class:`~hybrid_vb.stream.OnlineEstimator` refuses or warns of beyond a malformed
argument: input that is well formed but physically implausible, or a run that looks
miscalibrated.

- an odometry reading whose translation implies a speed above :data:`MAX_ODOMETRY_SPEED`, or
  whose yaw a rate above :data:`MAX_YAW_RATE`, over the time since the previous frame (each
  reading is the motion between two input frames: at 25 fps over 0.04 s) is not used: it is
  taken as no reading (all NaN, its sigma kept); the first is named in a
  :class:`StreamOdometryWarning`, the later ones are not used either, without a warning (a
  stream in millimetres would warn every frame); a file's such rows likewise, one warning per
  file (:func:`gate_file_odometry`);
- ``wheel_odometry=True`` with no full ``[dx, dy, dyaw]`` reading in the first
  :data:`NO_FULL_READING_STEPS` keyframe steps: the covariances assume full readings
  (:class:`StreamOdometryWarning`, once); and ``wheel_odometry=False`` with a full reading
  over a keyframe step, where the file path, deciding from the readings, would lean on them
  (:class:`StreamOdometryWarning`, once);
- :data:`UNUSABLE_KEYFRAMES` keyframes in a row whose every box was dropped as unusable (a wrong
  calibration), once until a usable box comes again, and a principal point outside the image
  at construction (:class:`StreamCameraWarning`);
- and an estimator pickled or copied, refused (:class:`StreamCopyError`, :func:`refuse_copy`).

A file's feed (:func:`hybrid_vb.feed.run_file`) decides ``wheel_odometry`` from the whole file
(:func:`hybrid_vb.feed.full_odometry`) and keeps the file's own rules for its camera and boxes
(:mod:`hybrid_vb.inputs`): the second and third are the live stream's alone.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .errors import HybridVBError

MAX_ODOMETRY_SPEED = 10.0  # m/s: a reading's translation over its frame spacing beyond this
MAX_YAW_RATE = 10.0  # rad/s: a reading's yaw over its frame spacing beyond this
#: keyframe steps without a full reading after which wheel_odometry=True is warned of
NO_FULL_READING_STEPS = 5
#: keyframes in a row with boxes, none usable, after which the camera is warned of
UNUSABLE_KEYFRAMES = 3


class StreamOdometryWarning(UserWarning):
    """An odometry reading implausible for a camera carried by a person or a robot (faster than
    :data:`MAX_ODOMETRY_SPEED` or turning faster than :data:`MAX_YAW_RATE`) was not used (the
    first one is named; the later ones are not used either, without a warning),
    ``wheel_odometry=True`` had no full reading in its first :data:`NO_FULL_READING_STEPS`
    keyframe steps, or ``wheel_odometry=False`` got a full reading. Each of the three is given
    once per estimator, and again after ``reset``."""


class StreamCameraWarning(UserWarning):
    """The camera as given looks wrong: its principal point lies outside the image, or
    :data:`UNUSABLE_KEYFRAMES` keyframes in a row had boxes and every one was dropped as
    unusable (said once until a usable box comes again)."""


class StreamCopyError(HybridVBError, TypeError):
    """An :class:`~hybrid_vb.stream.OnlineEstimator` cannot be pickled or copied (a
    ``TypeError``, as ``pickle`` raises for what it cannot pickle)."""


def refuse_copy(est):
    """``OnlineEstimator.__reduce__``: pickling, ``copy.copy`` and ``copy.deepcopy`` refused in
    one line."""
    raise StreamCopyError(f"an {type(est).__name__} cannot be pickled or copied (its GTSAM "
                          "graph holds Python callbacks); to start over call reset(), or build "
                          "a new estimator (sharing the loaded one: estimator=...)")


# ---------------------------------------------------------------------- odometry
def implausible(readings, dt: float) -> np.ndarray:
    """bool (...): readings ``(..., 3)`` ``[dx, dy, dyaw]`` over ``dt`` s faster than
    :data:`MAX_ODOMETRY_SPEED` or turning faster than :data:`MAX_YAW_RATE` (the yaw wrapped to
    ``[-pi, pi]`` first, so over 0.4 s no turn is too fast; NaN: never)."""
    r = np.asarray(readings, dtype=np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        fast = np.hypot(r[..., 0], r[..., 1]) > MAX_ODOMETRY_SPEED * dt
        spun = np.abs(_wrapped(r[..., 2])) > MAX_YAW_RATE * dt
    return fast | spun


def _wrapped(yaw):
    """Yaw (rad) in ``[-pi, pi]``: a reading of ``2 pi - 0.08`` is the turn of ``-0.08``."""
    return np.arctan2(np.sin(yaw), np.cos(yaw))


def _why(reading: np.ndarray, dt: float) -> str:
    """What is implausible in ``reading`` over ``dt`` s, and what becomes of it."""
    parts = []
    speed, rate = np.hypot(reading[0], reading[1]) / dt, abs(float(_wrapped(reading[2]))) / dt
    if speed > MAX_ODOMETRY_SPEED:
        parts.append(f"{speed:.3g} m/s (MAX_ODOMETRY_SPEED {MAX_ODOMETRY_SPEED:g} m/s)")
    if rate > MAX_YAW_RATE:
        parts.append(f"{rate:.3g} rad/s (MAX_YAW_RATE {MAX_YAW_RATE:g} rad/s)")
    text = ", ".join(f"{v:.6g}" for v in reading)
    return (f"odometry reading [{text}] over {dt:.6g} s implies {' and '.join(parts)}: not "
            "used (taken as no reading)")


def gate_reading(odo, stamp: float, last: float | None):
    """``(odometry, notes)``: the parsed ``(reading, sigma)`` (or None) of a frame at ``stamp``
    (s; ``last``: the previous frame's, None at the first, whose reading is ignored) as it is
    with no note, or, when :func:`implausible`, as no reading (all NaN, the sigma kept: what a
    caller passing NaN gives) with ``[(StreamOdometryWarning, message)]``."""
    if odo is None or last is None:
        return odo, []
    reading, sigma = odo
    dt = stamp - last
    if not implausible(reading, dt):
        return odo, []
    return (np.full(3, np.nan), sigma), [(StreamOdometryWarning,
                                          f"frame at {stamp:g} s: {_why(reading, dt)}")]


def gate_file_odometry(seq, where: str = "sequence"):
    """``seq`` with its implausible odometry rows (:func:`implausible` over ``dt``) set to NaN
    (no reading), each named in a :class:`StreamOdometryWarning` (one per file: the first
    row and how many); ``seq`` itself when every row is plausible."""
    if seq.odometry is None:
        return seq
    bad = implausible(seq.odometry, float(seq.dt))
    if not bad.any():
        return seq
    import warnings

    rows = np.flatnonzero(bad)
    t = int(rows[0])
    many = f"{rows.size} rows not used, the first: " if rows.size > 1 else ""
    warnings.warn(f"{where}: key 'odometry': {many}step {t} (frame {t} -> {t + 1}): "
                  f"{_why(seq.odometry[t], float(seq.dt))}", StreamOdometryWarning,
                  stacklevel=3)
    odo = seq.odometry.copy()
    odo[bad] = np.nan
    return replace(seq, odometry=odo)


# ---------------------------------------------------------------------- the run
class StreamWatch:
    """The checks an estimator makes keyframe by keyframe (module docstring): what it warns
    of, and when; ``enabled=False`` (a file's feed): nothing."""

    def __init__(self, camera, wheel_odometry: bool, enabled: bool = True):
        self.camera = camera
        self.wheel = bool(wheel_odometry) and enabled
        self.no_wheel = not wheel_odometry and enabled  # full readings then warned of, once
        self.enabled = enabled
        self.ignored = 0  # implausible readings not used (the first is warned of)
        self.steps = 0  # keyframe steps so far without a full reading (while none came)
        self.full_seen = False
        self.bad: list[tuple[float, int]] = []  # (stamp, boxes) of the keyframes in a row
        self.bad_said = False

    def keyframe(self, stamp: float, n_boxes: int, n_usable: int, reading,
                 first: bool) -> list[tuple[type, str]]:
        """``[(warning class, message)]`` after the keyframe at ``stamp`` with ``n_boxes``
        boxes, ``n_usable`` of them usable, and its step's composed odometry ``reading``
        (``(reading, sigma)`` or None)."""
        out = []
        full = reading is not None and bool(np.isfinite(reading[0]).all())
        if self.no_wheel and full:
            self.no_wheel = False
            out.append((StreamOdometryWarning, (
                f"wheel_odometry=False, but the step to {stamp:g} s has a full [dx, dy, dyaw] "
                "odometry reading: the smoother does not lean on full readings for scale (a "
                "file with them does); with a wheel's readings, construct with "
                "wheel_odometry=True")))
        if self.wheel and not self.full_seen:
            if full:
                self.full_seen = True
            elif not first:
                self.steps += 1
                if self.steps == NO_FULL_READING_STEPS:
                    out.append((StreamOdometryWarning, (
                        f"wheel_odometry=True, but no full [dx, dy, dyaw] reading came in the "
                        f"first {self.steps} keyframe steps (to {stamp:g} s; none given, or a "
                        "gyroscope's yaw alone): the covariances assume full readings and are "
                        "too small without them; without a wheel's readings, construct with "
                        "wheel_odometry=False")))
        if self.enabled and n_boxes:
            if n_usable:
                self.bad, self.bad_said = [], False
            elif not self.bad_said:
                self.bad.append((stamp, n_boxes))
                if len(self.bad) == UNUSABLE_KEYFRAMES:
                    self.bad_said = True
                    out.append((StreamCameraWarning, self._unusable_text()))
                    self.bad = []
        return out

    def readings(self, notes: list) -> list[tuple[type, str]]:
        """The notes of :func:`gate_reading` for a frame taken: the first implausible reading's
        alone (once per estimator, so a stream in millimetres does not warn every frame)."""
        if not notes:
            return []
        self.ignored += 1
        if self.ignored > 1:
            return []
        return [(kind, message + "; later implausible readings are not used either, without "
                 "a warning") for kind, message in notes]

    def _unusable_text(self) -> str:
        c = self.camera
        K, (w, h) = c.intrinsics, c.image_size
        n = sum(k for _, k in self.bad)
        return (f"the keyframes at {', '.join(f'{t:g}' for t, _ in self.bad)} s had {n} boxes "
                "and every one was dropped as unusable (FrameEstimate.dropped; FORMAT.md, "
                "unusable boxes): the camera moves on the network's guess alone; check "
                f"intrinsics (cx={K[0, 2]:g}, cy={K[1, 2]:g} px: swapped? feet must lie below "
                f"row cy), image_size ({int(w)}, {int(h)}) and camera_height "
                f"({c.camera_height:g} m), or a camera pitched up (pitch)")


def warn_principal_point(camera, quiet: bool = False) -> None:
    """A :class:`StreamCameraWarning` naming ``intrinsics`` when the principal point lies
    outside the image (a file with it is not refused, :func:`hybrid_vb.inputs.check_camera`:
    ``quiet`` for a file's feed)."""
    K, (w, h) = camera.intrinsics, camera.image_size
    cx, cy = float(K[0, 2]), float(K[1, 2])
    if quiet or (0 <= cx <= w and 0 <= cy <= h):
        return
    import warnings

    warnings.warn(f"intrinsics: principal point cx={cx:g}, cy={cy:g} px lies outside the "
                  f"{int(w)} x {int(h)} image (cx and cy swapped, or another camera's "
                  "image_size?): boxes are judged against it, those with feet above row cy "
                  "are dropped", StreamCameraWarning, stacklevel=3)
