"""What :class:`~hybrid_vb.stream.OnlineEstimator` refuses or warns of beyond a malformed
argument:

- an odometry reading whose translation implies a speed above :data:`MAX_ODOMETRY_SPEED`, or
  whose yaw a rate above :data:`MAX_YAW_RATE`, over the time since the previous frame (each
  reading is the motion between two input frames: at 25 fps over 0.04 s) is not used: it is
  taken as no reading (all NaN, its sigma kept) and named in a
  :class:`StreamOdometryWarning`; a file's such rows likewise (:func:`gate_file_odometry`);
- ``wheel_odometry=True`` with no full ``[dx, dy, dyaw]`` reading in the first
  :data:`NO_FULL_READING_STEPS` keyframe steps: the covariances assume full readings
  (:class:`StreamOdometryWarning`, once);
- an estimator pickled or copied, refused (:class:`StreamCopyError`, :func:`refuse_copy`).

A file's feed (:func:`hybrid_vb.feed.run_file`) decides ``wheel_odometry`` from the whole file
(:func:`hybrid_vb.feed.full_odometry`): the second is the live stream's alone.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .errors import HybridVBError

MAX_ODOMETRY_SPEED = 10.0  # m/s: a reading's translation over its frame spacing beyond this
MAX_YAW_RATE = 10.0  # rad/s: a reading's yaw over its frame spacing beyond this
#: keyframe steps without a full reading after which wheel_odometry=True is warned of
NO_FULL_READING_STEPS = 5


class StreamOdometryWarning(UserWarning):
    """An odometry reading implausible for a camera carried by a person or a robot (faster than
    :data:`MAX_ODOMETRY_SPEED` or turning faster than :data:`MAX_YAW_RATE`) was not used, or
    ``wheel_odometry=True`` had no full reading in its first :data:`NO_FULL_READING_STEPS`
    keyframe steps (given once per estimator, and again after ``reset``)."""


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
    :data:`MAX_ODOMETRY_SPEED` or turning faster than :data:`MAX_YAW_RATE` (NaN: never)."""
    r = np.asarray(readings, dtype=np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        fast = np.hypot(r[..., 0], r[..., 1]) > MAX_ODOMETRY_SPEED * dt
        spun = np.abs(r[..., 2]) > MAX_YAW_RATE * dt
    return fast | spun


def _why(reading: np.ndarray, dt: float) -> str:
    """What is implausible in ``reading`` over ``dt`` s, and what becomes of it."""
    parts = []
    speed, rate = np.hypot(reading[0], reading[1]) / dt, abs(reading[2]) / dt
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

    def __init__(self, wheel_odometry: bool, enabled: bool = True):
        self.wheel = bool(wheel_odometry) and enabled
        self.steps = 0  # keyframe steps so far without a full reading (while none came)
        self.full_seen = False

    def keyframe(self, stamp: float, reading, first: bool) -> list[tuple[type, str]]:
        """``[(warning class, message)]`` after the keyframe at ``stamp`` with its step's
        composed odometry ``reading`` (``(reading, sigma)`` or None)."""
        out = []
        if self.wheel and not self.full_seen:
            if reading is not None and np.isfinite(reading[0]).all():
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
        return out
