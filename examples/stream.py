"""Live use of hybrid_vb: a MOTChallenge file read line by line as if each frame's boxes had
just arrived from a tracker, one estimate printed per frame.

    python examples/stream.py                      # the shipped 25 fps walk (6 s, 151 frames)
    python examples/stream.py mine.txt --fps 30 --intrinsics FX FY CX CY --image-size W H \
        --camera-height 1.2 --frames 100

Each line printed: the frame number, the camera pose ``x y yaw`` (m, m, rad, first-camera
frame), how many tracks are estimated, whether the smoother fell back to the network
(``refine_failed``) and whether the frame was one of the network's 0.4 s steps (``key``; the
others are propagated from the last step). The defaults are the shipped example's camera
(see the header of examples/students_25fps.mot.txt).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

from hybrid_vb import OnlineEstimator

HERE = Path(__file__).resolve().parent


def frames(lines, fps: float):
    """``(frame, timestamp, boxes, rows)`` per frame of MOT ``lines`` (sorted by frame), as a
    live tracker would hand them over: frames between two listed ones come without boxes;
    ``rows``: the line numbers of the frame's rows (empty for those)."""
    current, boxes, rows = None, {}, []
    for number, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        f = line.replace(",", " ").split()
        try:
            frame, tid = int(float(f[0])), int(float(f[1]))
            left, top, w, h = (float(v) for v in f[2:6])
        except (ValueError, IndexError):
            raise ValueError(f"line {number}: not a MOT row (frame, id, left, top, width, "
                             f"height, ...): {line[:60]!r}") from None
        if current is not None and frame < current:
            raise ValueError(f"line {number}: frame {frame} after frame {current}: a stream "
                             "needs its rows in frame order (python -m hybrid_vb.data "
                             "import-mot reads any order)")
        if frame == current and tid in boxes:
            raise ValueError(f"line {number}: track {tid} twice in frame {frame}")
        if current is not None and frame != current:
            yield current, (current - 1) / fps, boxes, rows
            for gap in range(current + 1, frame):
                yield gap, (gap - 1) / fps, {}, []
            boxes, rows = {}, []
        current = frame
        boxes[tid] = [left, top, left + w, top + h]
        rows.append(number)
    if current is not None:
        yield current, (current - 1) / fps, boxes, rows


def where(frame: int, rows: list) -> str:
    """``frame 7 (line 12)`` or ``frame 7 (lines 12-15)``: a frame and its rows."""
    if not rows:
        return f"frame {frame}"
    lines = f"line {rows[0]}" if len(rows) == 1 else f"lines {rows[0]}-{rows[-1]}"
    return f"frame {frame} ({lines})"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mot", nargs="?", type=Path, default=HERE / "students_25fps.mot.txt")
    p.add_argument("--fps", type=float, default=25.0)
    p.add_argument("--intrinsics", nargs=4, type=float, default=[369.50, 369.50, 640, 360],
                   metavar=("FX", "FY", "CX", "CY"))
    p.add_argument("--image-size", nargs=2, type=int, default=[1280, 720], metavar=("W", "H"))
    p.add_argument("--camera-height", type=float, default=1.6, help="metres")
    p.add_argument("--refine", choices=("on", "off"), default="on")
    p.add_argument("--frames", type=int, default=None, help="stop after this many frames")
    a = p.parse_args(argv)
    if not (np.isfinite(a.fps) and a.fps > 0):
        p.error(f"--fps must be a positive number of frames per second, got {a.fps:g}")
    if a.frames is not None and a.frames < 1:
        p.error(f"--frames must be at least 1, got {a.frames}")
    # the library's warnings (a gap in the stream, a rate that misses its steps) on one line
    warnings.showwarning = lambda message, category, *_: print(
        f"warning: {message} ({category.__name__})", file=sys.stderr)
    fx, fy, cx, cy = a.intrinsics
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    try:  # one line, as the library's commands do
        est = OnlineEstimator(K, a.image_size, a.camera_height, refine=a.refine == "on")
        fh = open(a.mot)
    except OSError as exc:
        print(f"error: {a.mot}: {exc.strerror}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("frame        x        y      yaw  tracks  refine_failed  key")
    with fh:  # read lazily: each frame is estimated before the next is read
        try:
            for i, (frame, stamp, boxes, rows) in enumerate(frames(fh, a.fps)):
                if a.frames is not None and i >= a.frames:
                    break
                try:
                    e = est.update(boxes, stamp)
                except ValueError as exc:  # a bad box: the library names the track
                    raise ValueError(f"{where(frame, rows)}: {exc}") from None
                x, y, yaw = np.round(e.camera, 3) + 0.0  # no -0.000
                print(f"{frame:5d} {x:8.3f} {y:8.3f} {yaw:8.3f} {len(e.positions):7d} "
                      f"{int(e.refine_failed):14d} {'yes' if e.keyframe else 'no':>4}",
                      flush=True)
        except (ValueError, UnicodeDecodeError) as exc:  # a bad row or box: say where
            print(f"error: {a.mot}: {exc}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
