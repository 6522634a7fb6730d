"""A carrier's own odometry, as a pose log, into a ``sequence.npz`` (FORMAT.md ``odometry``).

A robot logs its wheel odometry, a phone its orientation, as timestamped poses; FORMAT.md wants
one reading per frame step, ``[dx, dy, dyaw]`` of camera t in the frame of camera t - 1.
:func:`read_tum` reads a TUM trajectory (``timestamp x y z qx qy qz qw``, the format ``python
-m hybrid_vb.export --tum`` writes and evo reads) in the carrier's **ground frame** (x forward,
y left, z up; ROS REP 103's ``base_link`` in its ``odom`` frame) and keeps its planar part
``[x, y, yaw]``; :func:`readings_at` interpolates those poses at each frame's time (along the
SE(2) geodesic between the two samples around it) and differences them into readings;
:func:`add_odometry` does both for a sequence and writes it (``python -m hybrid_vb.data
add-odometry``). A frame outside the log's time span, or between two samples further apart
than ``max_gap``, has no pose: its steps get a row of NaN (no reading). ``kind="gyro"`` keeps
the turn alone (NaN in ``dx, dy``: a gyroscope's orientation log). Frame t of the sequence is
at ``first_frame_time + t * dt`` on the log's clock (by default the log's first pose is the
sequence's first frame, as for the TUM files ``export`` writes; an ``import-mot`` file's first
frame is its first box's, :func:`video_offset` seconds into the video); a camera mounted off
the logged body's
origin (``mount``: its ground pose in the body's frame) moves by more than the body in a turn,
and its readings are the camera's.

The model assumes a level camera, so a log whose poses are tilted (a camera's optical frame, z
forward, is 90 degrees off level) is refused in one line instead of read as a wrong yaw.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .. import geometry as geo
from ..errors import ConfigError, FormatError
from ..sequence import Sequence, load_sequence, save_sequence
from .text_rows import text_rows

MAX_TILT_DEG = 30.0  # median tilt from level above which a log is not a ground frame
# |norm - 1| above which a row's quaternion is refused. Rounding each component to d decimals
# moves the norm by at most 0.5e-d times the sum of |q_i| (<= 2): 1e-6 at 6 decimals, 1e-4 at
# 4, 1e-3 at 3; float32 quaternions are within 1e-7. A larger error is no rounding but a wrong
# column (qw = 5 kept its row's qz and read back a fifth of the turn once normalised), which
# normalising would hide as a wrong yaw.
QUAT_NORM_TOL = 1e-3
MAX_MEDIAN_STEP_S = 600.0  # a median sample spacing above this is not seconds (e.g. ns)
# a median spacing of 5-100 (a 10-200 Hz log in milliseconds) over more than an hour reads as
# milliseconds: a pose logged every 5-100 s for an hour is no odometry a video is aligned with
MS_STEP_RANGE = (5.0, 100.0)
MS_SPAN_S = 3600.0
KINDS = ("wheel", "gyro")


@dataclass
class PoseLog:
    """The planar part of a pose log, K samples in time order.

    Attributes
    ----------
    t : ndarray (K,) float
        Timestamps in seconds, strictly increasing.
    pose : ndarray (K, 3) float
        ``[x, y, yaw]`` (m, rad) in the log's ground frame.
    tilt_deg : float
        The samples' median angle between their z axis and the vertical, degrees.
    source : str
        The file read.
    """

    t: np.ndarray
    pose: np.ndarray
    tilt_deg: float
    source: str


def read_tum(path: str | os.PathLike) -> PoseLog:
    """Read a TUM trajectory: one ``timestamp x y z qx qy qz qw`` row per pose (whitespace or
    comma separated; blank lines and ``#`` lines skipped; the quaternion unit to
    :data:`QUAT_NORM_TOL`, then normalised). Returns its planar part; a malformed row, a
    non-finite number, a zero or non-unit quaternion, a timestamp not after the previous one,
    fewer than two poses, timestamps that are not seconds (:data:`MAX_MEDIAN_STEP_S`) or a
    tilted log (:data:`MAX_TILT_DEG`) is a one-line :class:`FormatError` naming the file (and
    the line, for a row)."""
    path = Path(path)
    rows, lines = [], []
    for i, s, _ in text_rows(path, "a TUM trajectory"):
        fields = s.replace(",", " ").split()  # commas and spaces alike, mixed too
        if len(fields) != 8:
            raise FormatError(f"{path}:{i}: expected 8 numbers 'timestamp x y z qx qy qz qw', "
                              f"got {len(fields)}: {s[:60]!r}")
        try:
            v = [float(f) for f in fields]
        except ValueError:
            hint = (" (a header line? start it with '#')"
                    if not rows and any(c.isalpha() for c in fields[0]) else "")
            raise FormatError(f"{path}:{i}: not a number in {s[:60]!r}{hint}") from None
        if not all(math.isfinite(x) for x in v):
            raise FormatError(f"{path}:{i}: non-finite value in {s[:60]!r}")
        norm = math.hypot(*v[4:])
        if norm < 1e-9:
            raise FormatError(f"{path}:{i}: zero quaternion (qx qy qz qw all 0)")
        if abs(norm - 1.0) > QUAT_NORM_TOL:
            raise FormatError(f"{path}:{i}: the quaternion qx qy qz qw has norm {norm:.6g}, "
                              f"not 1 (to {QUAT_NORM_TOL:g}): no rotation as TUM writes one; "
                              "check the columns")
        if rows and v[0] <= rows[-1][0]:
            raise FormatError(f"{path}:{i}: timestamp {v[0]!r} is not after the previous "
                              f"{rows[-1][0]!r} (poses must be in time order, one per time)")
        rows.append(v)
        lines.append(i)
    if len(rows) < 2:
        raise FormatError(f"{path}: needs at least 2 poses, found {len(rows)}")
    a = np.asarray(rows, dtype=np.float64)
    step = float(np.median(np.diff(a[:, 0])))
    if step > MAX_MEDIAN_STEP_S:
        raise FormatError(f"{path}: the timestamps step by a median of {step:.4g}, not seconds "
                          "apart as a pose log's are (TUM timestamps are seconds; divide "
                          "nanoseconds by 1e9)")
    if MS_STEP_RANGE[0] <= step <= MS_STEP_RANGE[1] and a[-1, 0] - a[0, 0] > MS_SPAN_S:
        raise FormatError(f"{path}: the timestamps step by a median of {step:.4g}, "
                          f"{1e3 / step:.2g} poses a second if seconds, as a log in "
                          "milliseconds would (TUM timestamps are seconds; divide "
                          "milliseconds by 1000)")
    q = a[:, 4:] / np.linalg.norm(a[:, 4:], axis=1, keepdims=True)
    qx, qy, qz, qw = q.T
    # rotation matrix entries: the body's x axis in the world (r00, r10) and its z axis' height
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r10 = 2 * (qx * qy + qw * qz)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    tilt = float(np.degrees(np.median(np.arccos(np.clip(r22, -1.0, 1.0)))))
    if tilt > MAX_TILT_DEG:
        raise FormatError(
            f"{path}: the poses are tilted {tilt:.0f} deg from level (median): not a ground "
            "frame; give the carrier's odometry with x forward, y left, z up (a camera's "
            "optical frame, z forward, is 90 deg off), the quaternion as TUM orders it, "
            "qx qy qz qw (not w first)")
    pose = np.stack([a[:, 1], a[:, 2], np.arctan2(r10, r00)], axis=1)
    return PoseLog(t=a[:, 0].copy(), pose=pose, tilt_deg=tilt, source=str(path))


def poses_at(log: PoseLog, times: np.ndarray, max_gap: float) -> np.ndarray:
    """(F, 3) planar poses of ``log`` at ``times`` (F,) s: along the SE(2) geodesic between the
    samples around each time, the sample itself at its own time; NaN outside the log's span
    or between two samples more than ``max_gap`` s apart."""
    times = np.asarray(times, dtype=np.float64)
    out = np.full((times.size, 3), np.nan)
    k = np.searchsorted(log.t, times, side="right") - 1  # the sample at or before each time
    inside = (k >= 0) & (times <= log.t[-1])
    exact = inside & (log.t[np.clip(k, 0, None)] == times)
    out[exact] = log.pose[k[exact]]
    a = np.clip(k, 0, log.t.size - 2)  # the interval [a, a + 1] around each time
    gap = log.t[a + 1] - log.t[a]
    between = inside & ~exact & (gap <= max_gap)
    s = (times[between] - log.t[a[between]]) / gap[between]
    out[between] = geo.pose_interpolate(log.pose[a[between]], log.pose[a[between] + 1], s)
    return out


def readings_at(log: PoseLog, times: np.ndarray, kind: str = "wheel",
                max_gap: float = 1.0, mount=None) -> np.ndarray:
    """(F - 1, 3) readings ``[dx, dy, dyaw]`` between consecutive ``times`` (F,) s: the motion
    of the camera at ``times[t]`` in the frame of the camera at ``times[t - 1]``
    (:func:`~hybrid_vb.geometry.pose_between`, FORMAT.md's convention), the camera's ground
    frame being the logged pose composed with ``mount`` (3,) ``[x, y, yaw]``, the camera's
    pose in the logged body's frame (None: the same frame). A step with either end without a
    pose (:func:`poses_at`) is a row of NaN; ``kind="gyro"``: NaN in ``dx, dy`` (the turn
    alone)."""
    if kind not in KINDS:
        raise ConfigError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    P = poses_at(log, times, max_gap)
    if mount is not None:
        P = geo.pose_compose(P, np.broadcast_to(np.asarray(mount, dtype=np.float64), P.shape))
    odo = np.full((max(P.shape[0] - 1, 0), 3), np.nan)
    ok = np.isfinite(P[:-1]).all(1) & np.isfinite(P[1:]).all(1)
    if ok.any():
        odo[ok] = geo.pose_between(P[:-1][ok], P[1:][ok])
    if kind == "gyro":
        odo[:, :2] = np.nan
    return odo


def video_offset(seq: Sequence) -> float:
    """Seconds from the video's first frame to the sequence's first frame: for an
    ``import-mot`` file (``frame_ids`` and the ``mot_fps`` extra), ``(frame_ids[0] - 1) /
    mot_fps`` (MOT frames count from 1, and a tracker's first frames may hold no box); 0 for
    any other file. ``add-odometry`` names it: a log that started with the video needs
    ``--first-frame-time`` = its first timestamp plus this."""
    fps = seq.extras.get("mot_fps")
    if seq.frame_ids is None or fps is None:
        return 0.0
    return (int(seq.frame_ids[0]) - 1) / float(fps)


def with_log(seq: Sequence, log: PoseLog, sigma, kind: str = "wheel",
             first_frame_time: float | None = None, max_gap: float = 1.0,
             mount=None) -> tuple[Sequence, int]:
    """``seq`` with ``odometry`` = :func:`readings_at` of ``log`` at its frames' times
    (``first_frame_time + t * seq.dt``; None: the log's first timestamp; ``mount``: the
    camera's pose in the logged body's frame) and
    ``odometry_sigma`` = ``sigma`` (3,) ``[m, m, rad]`` per step of ``seq.dt`` (a simulated
    sensor's stored ``odometry_*`` parameters, now stale, left out). Returns the
    sequence and how many of its T - 1 steps have no reading; a log that covers no step is a
    one-line :class:`ConfigError`."""
    sig = np.asarray(sigma, dtype=np.float64).reshape(-1)
    if sig.shape != (3,) or not np.isfinite(sig).all() or (sig <= 0).any():
        raise ConfigError(f"--sigma must be 3 finite numbers > 0 [m, m, rad], got "
                          f"{np.asarray(sigma).tolist()}")
    if mount is not None and not (np.shape(mount) == (3,) and np.isfinite(mount).all()):
        raise ConfigError(f"--mount must be 3 finite numbers [x m, y m, yaw rad], got "
                          f"{np.asarray(mount).tolist()}")
    if not (math.isfinite(max_gap) and max_gap > 0):
        raise ConfigError(f"--max-gap must be a positive number of seconds, got {max_gap!r}")
    t0 = float(log.t[0]) if first_frame_time is None else float(first_frame_time)
    if not math.isfinite(t0):
        raise ConfigError(f"--first-frame-time must be finite, got {first_frame_time!r}")
    times = t0 + np.arange(seq.T, dtype=np.float64) * float(seq.dt)
    odo = readings_at(log, times, kind, max_gap, mount)
    missing = int((~np.isfinite(odo[:, 2])).sum())
    if missing == odo.shape[0]:
        raise ConfigError(
            f"{log.source}: no frame step lies inside the log's time span "
            f"[{log.t[0]:.3f}, {log.t[-1]:.3f}] s with samples at most {max_gap:g} s apart "
            f"(the sequence's frames run {times[0]:.3f} .. {times[-1]:.3f} s on the log's "
            "clock); set --first-frame-time to the log's time of the first frame (TUM "
            "timestamps are seconds)")
    # a simulated sensor's stored parameters (data build --odometry) describe readings no
    # longer there
    extras = {k: v for k, v in seq.extras.items() if not k.startswith("odometry_")}
    return replace(seq, odometry=odo, odometry_sigma=sig, extras=extras), missing


def add_odometry(seq_path: str | os.PathLike, tum_path: str | os.PathLike,
                 out: str | os.PathLike, sigma, kind: str = "wheel",
                 first_frame_time: float | None = None, max_gap: float = 1.0,
                 mount=None) -> tuple[Sequence, PoseLog, int]:
    """Read ``seq_path`` and the TUM log ``tum_path``, put the log's readings into the
    sequence (:func:`with_log`) and write it to ``out`` atomically (validated, FORMAT.md).
    Returns the new sequence, the log and the count of steps without a reading."""
    seq = load_sequence(seq_path)
    log = read_tum(tum_path)
    new, missing = with_log(seq, log, sigma, kind, first_frame_time, max_gap, mount)
    save_sequence(new, out)
    return new, log, missing
