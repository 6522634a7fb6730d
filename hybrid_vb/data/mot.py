"""MOTChallenge track files to and from ``sequence.npz``.

A MOTChallenge file has one row per box, ``frame, id, bb_left, bb_top, bb_width, bb_height,
conf, x, y, z``: frames numbered from 1, boxes in pixels, ``x, y, z`` usually -1. Rows of 6 to
10 columns, comma or whitespace separated, are read; blank lines and lines starting with ``#``
are skipped. A missing ``conf`` column reads as 1.

:func:`read_mot` parses and checks the rows (one-line :class:`~hybrid_vb.errors.FormatError`
naming the file and line), :func:`mot_to_sequence` lays them out as a :class:`Sequence`
(FORMAT.md) with the camera the user states, :func:`import_mot` does both and writes the file,
and :func:`write_mot` is the inverse (one row per observed box).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, FormatError
from ..export import write_text_atomic
from ..inputs import outside_image
from ..level import check_pitch, level_boxes
from ..sequence import Sequence, save_sequence
from ..undistort import check_distortion, undistort_boxes
from .attitude import level_by_frame, read_attitude
from .text_rows import text_rows

COLUMNS = ("frame", "id", "bb_left", "bb_top", "bb_width", "bb_height", "conf", "x", "y", "z")
MIN_COLUMNS, MAX_COLUMNS = 6, len(COLUMNS)
MAX_BOX_ENTRIES = 50_000_000  # T * N above this is a frame-number typo, not a sequence
_MAX_INT = 2**53  # integers a float holds exactly


@dataclass
class MotTable:
    """The rows of a MOT file that passed ``min_conf``, K of them.

    Attributes
    ----------
    frames, ids : ndarray (K,) int
        MOT frame number (>= 1) and track id of each row.
    boxes : ndarray (K, 4) float
        ``[left, top, left + width, top + height]`` pixels.
    conf : ndarray (K,) float
    lines : ndarray (K,) int
        Line number (from 1) of each row in the file.
    n_rows, n_dropped : int
        Data rows read, and rows dropped for ``conf < min_conf``.
    source : str
        The file read.
    """

    frames: np.ndarray
    ids: np.ndarray
    boxes: np.ndarray
    conf: np.ndarray
    lines: np.ndarray
    n_rows: int
    n_dropped: int
    source: str


def _show(text: str, limit: int = 40) -> str:
    r = repr(text)
    return r if len(r) <= limit else r[: limit - 4] + "...'"


def _parse_row(fields: list[str], where: str, frame_offset: int = 0) -> list[float]:
    """The 6 to 10 numbers of one row (``frame_offset`` added to its frame); ``where`` =
    ``"FILE: line K"`` for the errors."""

    def fail(msg: str):
        raise FormatError(f"{where}: {msg}")

    if len(fields) < MIN_COLUMNS:
        fail(f"expected at least {MIN_COLUMNS} columns ({', '.join(COLUMNS[:MIN_COLUMNS])}), "
             f"got {len(fields)}")
    if len(fields) > MAX_COLUMNS:
        fail(f"expected at most {MAX_COLUMNS} columns ({', '.join(COLUMNS)}), got {len(fields)}")
    vals = []
    for name, text in zip(COLUMNS, fields):
        try:
            v = float(text)
        except ValueError:
            hint = (" (a header line? MOT files have none: remove it)"
                    if name == "frame" and any(c.isalpha() for c in text) else "")
            fail(f"column '{name}' is not a number: {_show(text)}{hint}")
        if not math.isfinite(v):
            fail(f"column '{name}' must be finite, got {_show(text)}")
        vals.append(v)
    for name, text, v in zip(COLUMNS[:2], fields, vals):
        if abs(v) >= _MAX_INT:
            fail(f"column '{name}' is {_show(text)}: at most {_MAX_INT - 1} in size (the "
                 "largest integer a float holds exactly)")
        if v != int(v):
            fail(f"column '{name}' must be an integer, got {_show(text)}")
    vals[0] += frame_offset
    if vals[0] < 1:
        hint = (" (a file numbered from 0? --frame-offset 1)" if vals[0] == 0 and not frame_offset
                else "")
        fail(f"frame must be >= 1 (MOT frames are numbered from 1), got {int(vals[0])}"
             f"{f' with --frame-offset {frame_offset}' if frame_offset else ''}{hint}")
    left, top, w, h = vals[2:6]
    if w <= 0 or h <= 0:
        fail(f"bb_width and bb_height must be > 0, got {w!r} x {h!r}")
    if not (left + w > left and top + h > top) or not math.isfinite(left + w + top + h):
        fail(f"box [{left!r}, {top!r}] + [{w!r}, {h!r}] is too small for its position")
    return vals + [1.0, -1.0, -1.0, -1.0][len(vals) - MIN_COLUMNS:]  # conf 1, x y z -1


def read_mot(path: str | os.PathLike, min_conf: float | None = None,
             frame_offset: int = 0) -> MotTable:
    """Read and check a MOTChallenge track file.

    Rows with ``conf < min_conf`` are dropped (and counted); ``frame_offset`` is added to
    every frame number (1 for a file numbered from 0, as some trackers write). Raises
    :class:`FormatError` with one line naming the file and the line number: non-numeric or
    non-finite fields, fewer than
    6 or more than 10 columns, a frame < 1, a non-integer frame or id, ``bb_width`` or
    ``bb_height`` <= 0, the same (frame, id) twice, no rows at all or none left by
    ``min_conf``.
    """
    path = Path(path)
    if min_conf is not None and not math.isfinite(min_conf):
        raise ConfigError(f"--min-conf must be a finite number, got {min_conf}")
    rows: list[list[float]] = []
    lines: list[int] = []
    seen: dict[tuple[int, int], int] = {}
    for lineno, _, fields in text_rows(path, "a MOT track file"):
        where = f"{path}: line {lineno}"
        vals = _parse_row(fields, where, frame_offset)
        key = (int(vals[0]), int(vals[1]))
        if key in seen:
            hint = (" (id -1: a detections file? import-mot needs tracks)"
                    if key[1] == -1 else "")
            raise FormatError(f"{where}: frame {key[0]}, id {key[1]} already has a box "
                              f"on line {seen[key]}{hint}")
        seen[key] = lineno
        rows.append(vals)
        lines.append(lineno)
    if not rows:
        raise FormatError(f"{path}: no rows (the file is empty or holds only comments)")
    a = np.array(rows, dtype=np.float64).reshape(-1, MAX_COLUMNS)
    keep = np.ones(len(a), bool) if min_conf is None else a[:, 6] >= min_conf
    if not keep.any():
        raise FormatError(f"{path}: all {len(a)} rows have conf < {min_conf} (--min-conf)")
    a = a[keep]
    left, top = a[:, 2], a[:, 3]
    boxes = np.stack([left, top, left + a[:, 4], top + a[:, 5]], axis=1)
    return MotTable(frames=a[:, 0].astype(np.int64), ids=a[:, 1].astype(np.int64), boxes=boxes,
                    conf=a[:, 6].copy(), lines=np.asarray(lines, np.int64)[keep],
                    n_rows=len(rows), n_dropped=int((~keep).sum()), source=str(path))


def frame_gcd(table: MotTable) -> int:
    """Greatest common divisor of the frame numbers' offsets from the first (0: one frame)."""
    return int(np.gcd.reduce(table.frames - table.frames.min()))


def _positive(name: str, v: float) -> float:
    if not math.isfinite(v) or v <= 0:
        raise ConfigError(f"{name} must be a finite number > 0, got {v}")
    return float(v)


def camera_intrinsics(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """(3, 3) pinhole matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (pixels), checked."""
    _positive("--intrinsics FX", fx)
    _positive("--intrinsics FY", fy)
    for name, v in (("CX", cx), ("CY", cy)):
        if not math.isfinite(v):
            raise ConfigError(f"--intrinsics {name} must be finite, got {v}")
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def _camera_args(fps, image_size, camera_height, pedestrian_height, frame_step):
    """Checked ``(fps, (w, h), camera_height, pedestrian_height, frame_step)``."""
    fps = _positive("--fps", fps)
    if int(frame_step) != frame_step or frame_step < 1:
        raise ConfigError(f"--frame-step must be an integer >= 1, got {frame_step}")
    w, h = image_size
    if int(w) != w or int(h) != h or w <= 0 or h <= 0:
        raise ConfigError(f"--image-size must be two integers > 0, got {w} {h}")
    return (fps, (int(w), int(h)), _positive("--camera-height", camera_height),
            _positive("--pedestrian-height", pedestrian_height), int(frame_step))


def _pitch(pitch_deg, what: str = "--pitch") -> float:
    """``--pitch`` (or ``--roll``) in degrees, checked, as radians."""
    try:
        return check_pitch(math.radians(float(pitch_deg)), what)
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc).replace("a number of radians", "a number of degrees")) from None


def _distortion(coeffs):
    """A :class:`~hybrid_vb.undistort.Lens` as it is, or ``--distortion``'s numbers checked."""
    try:
        return check_distortion(coeffs, "--distortion")
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def mot_to_sequence(table: MotTable, *, fps: float, intrinsics: np.ndarray,
                    image_size: tuple[int, int], camera_height: float,
                    pedestrian_height: float = 1.7, frame_step: int = 1,
                    pitch_deg: float = 0.0, roll_deg: float = 0.0,
                    attitude: dict | None = None, distortion=None) -> Sequence:
    """Lay the rows out as a :class:`Sequence` (FORMAT.md ``sequence.npz``).

    ``frame_ids`` = every ``frame_step``-th MOT frame number from the first to the last row,
    ``track_ids`` = the MOT ids sorted, ``boxes[t, n]`` = the row of (frame, id), all NaN where
    there is none. ``dt = frame_step / fps`` seconds (``fps``: frames per second of the MOT
    frame numbers). ``intrinsics`` (3, 3) from :func:`camera_intrinsics`, ``image_size`` =
    (width, height) pixels, heights in metres. ``pitch_deg``: the camera's optical axis that
    many degrees below the horizontal (negative: above); the boxes are moved to the level
    camera FORMAT.md needs (:func:`hybrid_vb.level.level_boxes`) and the angle kept as
    ``levelled_pitch_deg``; ``roll_deg`` likewise, the camera rolled about its axis (positive:
    the image's right side lower), kept as ``levelled_roll_deg``. ``attitude``: instead, each
    frame's own ``{frame: (pitch, roll)}`` (rad, :func:`hybrid_vb.data.attitude.read_attitude`),
    kept as ``levelled_attitude_deg`` (T, 2). ``distortion``: the lens's ``[k1, k2, p1, p2,
    k3]`` (OpenCV's model) or a :class:`hybrid_vb.undistort.Lens` (a fisheye's), undone first
    (:func:`hybrid_vb.undistort.undistort_boxes`; kept as ``undistorted_model`` and
    ``undistorted_coeffs``). Raises :class:`ConfigError`
    for a bad argument, :class:`FormatError` for a row off the ``frame_step`` grid or rows in
    a single frame.
    """
    fps, (w, h), camera_height, pedestrian_height, frame_step = _camera_args(
        fps, image_size, camera_height, pedestrian_height, frame_step)
    pitch, roll = _pitch(pitch_deg), _pitch(roll_deg, "--roll")
    src = table.source
    first, last = int(table.frames.min()), int(table.frames.max())
    off = (table.frames - first) % frame_step
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise FormatError(f"{src}: line {table.lines[i]}: frame {table.frames[i]} is not on the "
                          f"--frame-step {frame_step} grid from frame {first}")
    T = (last - first) // frame_step + 1
    if T < 2:
        raise FormatError(f"{src}: every row is in frame {first}; a sequence needs rows in at "
                          "least 2 frames")
    track_ids, col = np.unique(table.ids, return_inverse=True)
    N = len(track_ids)
    if T * N > MAX_BOX_ENTRIES:
        raise FormatError(f"{src}: frames {first}..{last} and {N} tracks make a {T} x {N} box "
                          "array, too large (a typo in the frame column?)")
    boxes = np.full((T, N, 4), np.nan)
    boxes[(table.frames - first) // frame_step, col.reshape(-1)] = table.boxes
    extras = {}
    if distortion is not None or attitude is not None or pitch or roll:
        # FORMAT.md's outside clause, judged here on the boxes the camera drew: the moved
        # boxes of a lens or a pitched camera reach beyond [0, W] x [0, H]
        # (hybrid_vb.inputs.boxes_moved)
        off = outside_image(boxes, w, h)
        boxes[off] = np.nan
        extras["mot_dropped_outside"] = np.array(int(off.sum()), np.int64)
        # and which boxes the frame's bottom border cut: moved, their bottom is off the
        # image height, where the estimator would look for it (smoother.clipped_bottom)
        from ..smoother import CLIPPED_BOTTOM_PX

        with np.errstate(invalid="ignore"):
            extras["bottom_cut"] = np.abs(boxes[..., 3] - h) <= CLIPPED_BOTTOM_PX
    if distortion is not None:
        lens = _distortion(distortion)
        boxes = undistort_boxes(boxes, intrinsics, lens)
        extras["undistorted_model"] = np.array(lens.model)
        extras["undistorted_coeffs"] = np.array(lens.coeffs)
    if attitude is not None:
        if pitch or roll:
            raise ConfigError("--attitude gives each frame's pitch and roll: no --pitch / --roll "
                              "with it")
        frame_ids = first + frame_step * np.arange(T, dtype=np.int64)
        boxes, angles = level_by_frame(boxes, frame_ids, intrinsics, attitude, src)
        extras["levelled_attitude_deg"] = angles
    elif pitch or roll:
        boxes = level_boxes(boxes, intrinsics, pitch, roll)
        extras["levelled_pitch_deg"] = np.array(float(pitch_deg))
        extras["levelled_roll_deg"] = np.array(float(roll_deg))
    extras |= {"source_file": np.array(src), "mot_fps": np.array(fps),
              "mot_frame_step": np.array(frame_step, np.int64),
              "mot_dropped_low_conf": np.array(table.n_dropped, np.int64)}
    return Sequence(dt=frame_step / fps, intrinsics=np.asarray(intrinsics, np.float64),
                    image_size=np.array([w, h], np.int64),
                    camera_height=camera_height, pedestrian_height=pedestrian_height,
                    track_ids=track_ids.astype(np.int64), boxes=boxes,
                    frame_ids=first + frame_step * np.arange(T, dtype=np.int64), extras=extras)


def import_mot(path: str | os.PathLike, out: str | os.PathLike, *, fps: float,
               intrinsics: np.ndarray, image_size: tuple[int, int], camera_height: float,
               pedestrian_height: float = 1.7, min_conf: float | None = None,
               frame_step: int = 1, pitch_deg: float = 0.0,
               roll_deg: float = 0.0,
               attitude: str | os.PathLike | None = None,
               distortion=None, frame_offset: int = 0) -> tuple[Sequence, MotTable]:
    """:func:`read_mot` + :func:`mot_to_sequence`, written to ``out`` with ``save_sequence``.

    The arguments are checked before the file is read. Returns the sequence and the table.
    """
    _camera_args(fps, image_size, camera_height, pedestrian_height, frame_step)
    if _pitch(pitch_deg) or _pitch(roll_deg, "--roll"):
        if attitude is not None:
            raise ConfigError("--attitude gives each frame's pitch and roll: no --pitch / "
                              "--roll with it")
    if distortion is not None:
        _distortion(distortion)
    angles = None if attitude is None else read_attitude(attitude)
    if int(frame_offset) != frame_offset:
        raise ConfigError(f"--frame-offset must be an integer, got {frame_offset}")
    table = read_mot(path, min_conf=min_conf, frame_offset=int(frame_offset))
    seq = mot_to_sequence(table, fps=fps, intrinsics=intrinsics, image_size=image_size,
                          camera_height=camera_height, pedestrian_height=pedestrian_height,
                          frame_step=frame_step, pitch_deg=pitch_deg, roll_deg=roll_deg,
                          attitude=angles, distortion=distortion)
    save_sequence(seq, out)
    return seq, table


def mot_text(seq: Sequence, frame_offset: int = 0) -> tuple[str, int]:
    """MOT rows for every observed box of ``seq`` and their number.

    ``frame`` = ``frame_ids[t]`` (``t + 1`` without them) ``+ frame_offset``, ``conf`` = 1,
    ``x, y, z`` = -1; floats at full precision. Ordered by frame, then by column.
    Raises :class:`ConfigError` when a written frame would be < 1.
    """
    frames = (np.arange(1, seq.T + 1) if seq.frame_ids is None
              else np.asarray(seq.frame_ids, np.int64)) + int(frame_offset)
    obs = seq.observed
    if obs.any() and frames[obs.any(1)].min() < 1:
        raise ConfigError(f"frame numbers start at {frames[obs.any(1)].min()} but MOT frames "
                          "are numbered from 1 (use a frame offset)")
    lines = []
    for t, n in np.argwhere(obs):
        u0, v0, u1, v1 = (float(x) for x in seq.boxes[t, n])
        lines.append(f"{int(frames[t])},{int(seq.track_ids[n])},{u0!r},{v0!r},{u1 - u0!r},"
                     f"{v1 - v0!r},1,-1,-1,-1")
    return "".join(s + "\n" for s in lines), len(lines)


def write_mot(seq: Sequence, path: str | os.PathLike, frame_offset: int = 0) -> int:
    """Write ``seq``'s boxes as a MOTChallenge file (atomically); returns the number of rows.

    See :func:`mot_text` for the layout; :func:`read_mot` reads it back.
    """
    text, n = mot_text(seq, frame_offset)
    write_text_atomic(path, text)
    return n
