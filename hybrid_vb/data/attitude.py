"""A camera's attitude per frame (an IMU's pitch and roll), to level each frame's boxes.

The file: one row ``frame,pitch_deg,roll_deg`` per frame (commas or spaces; ``#`` lines and
blank lines skipped; a header line ``frame,pitch_deg,roll_deg`` allowed), ``frame`` the track
file's frame number, the angles in degrees as :mod:`hybrid_vb.level` defines them (pitch:
the optical axis below the horizontal; roll: the image's right side lower).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..level import MAX_PITCH_RAD, level_boxes
from .text_rows import text_rows


def read_attitude(path: str | os.PathLike) -> dict[int, tuple[float, float]]:
    """``{frame: (pitch, roll)}`` in radians from an attitude file (module docstring).
    Raises :class:`FormatError` naming the file and line: not three numbers, a non-integer
    frame, an angle not finite or beyond 30 deg, a frame given twice, no rows."""
    path = Path(path)
    out: dict[int, tuple[float, float]] = {}
    for lineno, line, fields in text_rows(path, "an attitude file"):
        where = f"{path}:{lineno}"
        if not out and fields[0].lower() == "frame":
            continue  # the header
        try:
            frame, pitch, roll = (float(f) for f in fields)
        except ValueError:
            raise FormatError(f"{where}: expected 'frame,pitch_deg,roll_deg', got "
                              f"{line[:60]!r}") from None
        if not frame.is_integer():
            raise FormatError(f"{where}: frame {frame:g} is not an integer")
        for name, v in (("pitch", pitch), ("roll", roll)):
            if not math.isfinite(v) or abs(math.radians(v)) > MAX_PITCH_RAD:
                raise FormatError(f"{where}: {name} {v:g} deg: must be finite and within "
                                  f"+-{math.degrees(MAX_PITCH_RAD):g} deg")
        if int(frame) in out:
            raise FormatError(f"{where}: frame {int(frame)} given twice")
        out[int(frame)] = (math.radians(pitch), math.radians(roll))
    if not out:
        raise FormatError(f"{path}: no attitude rows")
    return out


def level_by_frame(boxes: np.ndarray, frame_ids: np.ndarray, intrinsics: np.ndarray,
                   attitude: dict[int, tuple[float, float]], where: str) -> tuple[np.ndarray,
                                                                              np.ndarray]:
    """``(boxes levelled, attitude (T, 2) deg)``: each frame's boxes ``(T, N, 4)`` moved to
    the level camera with that frame's pitch and roll (:func:`hybrid_vb.level.level_boxes`).
    A frame with boxes and no attitude row raises :class:`FormatError` naming ``where`` and
    the frame; a frame without boxes needs none (NaN in the returned angles)."""
    out = np.array(boxes, dtype=np.float64)
    angles = np.full((len(frame_ids), 2), np.nan)
    seen = np.isfinite(out).all(-1).any(-1)
    missing = [int(f) for t, f in enumerate(np.asarray(frame_ids))
               if seen[t] and int(f) not in attitude]
    if missing:
        rows = (f"its rows are frames {min(attitude)}..{max(attitude)}" if attitude
                else "it has no rows")
        hint = (" (numbered from 0? MOT frames count from 1)"
                if attitude and min(attitude) == 0 and int(frame_ids[0]) >= 1 else "")
        raise FormatError(f"{where}: frame {missing[0]} has boxes but no attitude row "
                          f"(--attitude: {len(missing)} frame{'s' if len(missing) > 1 else ''} "
                          f"with boxes missing, {rows}){hint}")
    for t, f in enumerate(np.asarray(frame_ids)):
        a = attitude.get(int(f))
        if a is None:
            continue
        angles[t] = np.degrees(a)
        if seen[t]:
            out[t] = level_boxes(out[t], intrinsics, *a)
    return out, angles
