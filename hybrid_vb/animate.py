"""``python -m hybrid_vb.animate RESULT.npz --sequence SEQ.npz --out walk.gif``: the estimate
frame by frame, as an animated GIF.

Each frame shows, on the left, what the camera saw at that frame (the input's boxes in the
image, one colour per track and labelled with its id, boxes the estimator dropped dashed grey,
the horizon where a level camera has it: the principal point's row) and, on the right, the
bird's-eye view the estimator made of it (the first camera's ground frame, metres): the
camera's path so far (refined solid, network alone dashed, truth grey when the sequence has
it), its pose now with the field of view and its 2-sigma ellipse, and each track's recent path
with its id and 2-sigma ellipse: a filled dot where the track has a box at that frame, a hollow
one where it is only predicted (out of view, occluded, its box dropped); a track unseen for
longer than ``--trail`` seconds is no longer drawn. The truth's positions at that frame are
grey crosses. The colours are :mod:`hybrid_vb.plots`'s.

The axes stay fixed over the whole walk; the GIF plays in real time (``--speed``), every
input frame up to 10 a second of walk (a 25 fps file: every 3rd) or every ``--every``-th.
A frame takes about 0.3 s and 0.4 MB of memory to draw at the default ``--dpi``, so at most
2000 are drawn. The GIF is written atomically (a temporary file, then ``os.replace``).
``python -m hybrid_vb.smooth FILE --animate walk.gif`` writes the same for its first input
with the defaults.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import deque
from pathlib import Path

import numpy as np

from .animate_draw import draw_frame, frame_context, new_figure
from .cli_text import ArgumentParser, plain
from .errors import ConfigError, run_cli
from .sequence import Result, Sequence

__all__ = ["GIF_MAX_MS", "MAX_FRAMES", "MAX_WALK_FPS", "MIN_FRAME_MS", "animate_result",
           "describe", "draw_frame", "frame_context", "frame_plan", "main"]

#: the shortest frame a GIF viewer honours (browsers show shorter ones at 100 ms): frames
#: closer in time than this are thinned
MIN_FRAME_MS = 20
#: the longest frame a GIF holds: its delays are 16-bit counts of 10 ms
GIF_MAX_MS = 655350
#: by default (no ``every``) at most this many frames are drawn per second of the walk
MAX_WALK_FPS = 10
#: the most frames one animation draws (each takes about SECONDS_PER_FRAME and 0.4 MB)
MAX_FRAMES = 2000
#: rough drawing time of one frame at 80 dpi, seconds (the plan said before a long run)
SECONDS_PER_FRAME = 0.3


def _rows(T: int, every: int, step_ms: float) -> np.ndarray:
    """Every ``every``-th of ``T`` frames and the last one: appended, or in place of the one
    before it where the two would be closer than :data:`MIN_FRAME_MS`."""
    rows = np.arange(0, T, every)
    if rows[-1] != T - 1:
        if (T - 1 - rows[-1]) * step_ms < MIN_FRAME_MS:
            rows[-1] = T - 1
        else:
            rows = np.append(rows, T - 1)
    return rows


def _count(T: int, every: int) -> int:
    """How many frames :func:`_rows` gives at most."""
    return (T - 1) // every + 1 + int((T - 1) % every != 0)


def frame_plan(T: int, dt: float, every: int | None = None,
               speed: float = 1.0) -> tuple[np.ndarray, np.ndarray, int]:
    """``(rows, ms, every)``: the input frames to draw (``rows`` (F,) int, ascending, the last
    one T - 1 always), how long each is shown (``ms`` (F,) int milliseconds) and the step.

    Frame ``rows[i]`` stands for the walk from ``rows[i] * dt`` until ``rows[i + 1] * dt``
    seconds (the last one, T - 1, until the walk's end, ``T * dt``: one frame's ``dt``, held at
    least :data:`MIN_FRAME_MS`), played ``speed`` times as fast. A GIF stores
    delays in units of 10 ms, so ``ms`` are multiples of 10 whose running sum is each frame's
    true end rounded to 10 ms: the playing time never drifts more than 5 ms (a 30 fps file
    plays 30, 40, 30, ... ms, not 30 ms flat, 11 % fast).

    ``every`` None (the default): every frame up to :data:`MAX_WALK_FPS` a second of walk (a
    25 fps file: every 3rd) and at most :data:`MAX_FRAMES` frames; either way the step is
    raised until no frame would last under :data:`MIN_FRAME_MS` (25 fps at ``speed`` 4: every
    2nd). Refused (:class:`~hybrid_vb.errors.ConfigError`, one line): ``every`` < 1, ``speed``
    not finite and > 0, a frame over :data:`GIF_MAX_MS` (the longest gap between two frames
    drawn, ``min(every, T - 1) * dt``, or the last one's ``dt``), a given ``every`` that draws
    over :data:`MAX_FRAMES` frames."""
    if every is not None and every < 1:
        raise ConfigError(f"--every must be an integer >= 1, got {every}")
    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"--speed must be a finite number > 0, got {speed}")
    step_ms = 1000.0 * float(dt) / speed  # one input frame, played
    if every is None:
        walk = math.ceil(1.0 / (MAX_WALK_FPS * float(dt)) - 1e-9)
        k = max(1, walk, -(-(T - 1) // (MAX_FRAMES - 2)) if T > MAX_FRAMES else 1)
    else:
        k = int(every)
    if step_ms * k < MIN_FRAME_MS:
        if not step_ms > MIN_FRAME_MS / 1e12:
            raise ConfigError(f"--speed {speed:g}: a frame of the walk would play for "
                              f"{step_ms:.3g} ms; give a speed nearer 1")
        k = max(k, math.ceil(MIN_FRAME_MS / step_ms - 1e-9))
    longest = max(min(k, T - 1), 1) * step_ms  # a step between frames drawn, or the last's
    if longest > GIF_MAX_MS:
        raise ConfigError(f"--speed {speed:g} with --every {k}: a frame would play for "
                          f"{longest / 1000:.4g} s, over a GIF's longest "
                          f"({GIF_MAX_MS / 1000:g} s); give a larger --speed or a smaller "
                          "--every")
    if every is not None and _count(T, k) > MAX_FRAMES:
        need = k
        while _count(T, need) > MAX_FRAMES:
            need = max(need + 1, -(-(T - 1) // (MAX_FRAMES - 2)))
        raise ConfigError(f"--every {every}: {_count(T, k)} frames to draw, over the "
                          f"{MAX_FRAMES} an animation draws (about {SECONDS_PER_FRAME:g} s and "
                          f"0.4 MB each); give --every {need} or more")
    rows = _rows(T, k, step_ms)
    ends = np.append((rows[1:] - rows[0]) * step_ms,
                     (rows[-1] - rows[0]) * step_ms + max(step_ms, MIN_FRAME_MS))
    stored = 10 * np.floor(ends / 10 + 0.5).astype(np.int64)
    return rows, np.diff(stored, prepend=0), k


def _ordinal(k: int) -> str:
    tail = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f"{k}{tail}"


def describe(ms: np.ndarray, every: int) -> str:
    """The plan in words: ``every 3rd input frame, 120 ms each`` (``ms``: :func:`frame_plan`'s
    durations, milliseconds)."""
    step = "every input frame" if every == 1 else f"every {_ordinal(every)} input frame"
    ms = np.asarray(ms)
    each = (f"{int(ms[0])} ms each" if (ms == ms[0]).all()
            else f"{ms.mean():.1f} ms each on average")
    return f"{step}, {each}"


def _check_name(path: Path, what: str) -> None:
    """A GIF's name, and no folder in its place."""
    if path.suffix.lower() != ".gif":
        raise ConfigError(f"{what}: an animation is written as a GIF; give a name ending in "
                          ".gif")
    if path.is_dir():
        raise ConfigError(f"{what}: is a folder; give a file name ending in .gif")


def _check_numbers(every, speed: float, trail_s: float, dpi: int) -> None:
    if every is not None and every < 1:
        raise ConfigError(f"--every must be an integer >= 1, got {every}")
    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"--speed must be a finite number > 0, got {speed}")
    if not (math.isfinite(trail_s) and trail_s >= 0):
        raise ConfigError(f"--trail must be a finite number of seconds >= 0, got {trail_s}")
    if not 20 <= dpi <= 300:
        raise ConfigError(f"--dpi must be between 20 and 300, got {dpi}")


def _check_folder(path: Path, what: str) -> None:
    """That ``path``'s folder, or the nearest of its parents that exists, takes files; no
    folder is made (write_atomic makes them when it writes)."""
    from .npzio import check_writable

    up = path.parent
    while not up.exists() and up != up.parent:
        up = up.parent
    check_writable(up, what)


def _check_pair(seq: Sequence, res: Result, relative: bool, seq_name: str,
                res_name: str) -> None:
    from .input_digest import check_made_from

    if seq.T != res.T or not np.array_equal(seq.track_ids, res.track_ids):
        raise ConfigError(f"{seq_name}: T={seq.T} and {seq.N} track ids do not match "
                          f"{res_name}'s T={res.T} and {res.N} track ids")
    check_made_from(res, seq, res_name, seq_name)
    if relative and ("rel_positions" not in res.extras or "rel_positions_cov" not in res.extras):
        raise ConfigError(f"{res_name}: the camera-frame view needs the result's "
                          "rel_positions (a refine-on result smooth wrote)")


def _palette(fig):
    """The figure drawn, as a palette ("P") image; the RGBA buffer is not kept."""
    from PIL import Image

    fig.canvas.draw()
    buf = fig.canvas.buffer_rgba()
    h, w = buf.shape[:2]
    rgb = Image.frombuffer("RGBA", (w, h), buf, "raw", "RGBA", 0, 1).convert("RGB")
    del buf
    return rgb.convert("P", palette=Image.Palette.ADAPTIVE)


def animate_result(seq: Sequence, res: Result, path, every: int | None = None,
                   speed: float = 1.0, trail_s: float = 4.0, dpi: int = 80,
                   name: str | None = None, progress: bool = False,
                   relative: bool = False, *,
                   _names: tuple[str, str, str] | None = None
                   ) -> tuple[Path, int, np.ndarray, int]:
    """Write an animated GIF of ``res`` (the estimate of ``seq``) to ``path``; returns
    ``(path, frames drawn, ms (F,) int: each frame's duration, the step: every how many input
    frames one was drawn)``.

    ``every``, ``speed``: :func:`frame_plan` (``every`` None: up to 10 frames a second of
    walk); ``trail_s``: seconds of each track's past drawn (and how long a track unseen stays
    drawn); ``dpi``: 20 to 300, 80 gives about 1100 x 420 pixels; ``relative``: the right panel
    in each frame's camera frame (``rel_positions`` with their covariances, which hold no drift
    term) instead of the world frame; ``progress``: a progress bar, and the plan on stderr
    before a long drawing.
    A result made from other inputs than ``seq`` (its ``input_digest``), a ``path`` not ending
    in ``.gif`` or that is a folder, a folder that takes no files and bad numbers are refused
    (:class:`~hybrid_vb.errors.ConfigError`, one line) before any drawing; ``_names``: how
    the errors name the GIF, the sequence and the result (the command line's options)."""
    path = Path(path)
    out_name, seq_name, res_name = _names or (str(path), name or "the sequence", "the result")
    _check_name(path, out_name)
    _check_numbers(every, speed, trail_s, dpi)
    _check_pair(seq, res, relative, seq_name, res_name)
    rows, ms, step = frame_plan(seq.T, float(seq.dt), every, speed)
    _check_folder(path, out_name)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from tqdm import tqdm

    from .npzio import write_atomic

    secs = len(rows) * SECONDS_PER_FRAME * max(1.0, dpi / 80)
    if progress and secs > 20:
        about = f"{secs / 60:.0f} min" if secs > 90 else f"{secs:.0f} s"
        print(f"drawing {len(rows)} of {seq.T} frames ({describe(ms, step)}), about {about}",
              file=sys.stderr)
    ctx = frame_context(seq, res, trail_s, relative, name)
    fig, axes = new_figure(seq, dpi)
    frames = deque()
    try:
        for t in tqdm(rows, desc="frames", unit="frame", disable=not progress, leave=False):
            draw_frame(fig, axes, seq, res, int(t), ctx)
            frames.append(_palette(fig))
    finally:
        plt.close(fig)
    first = frames.popleft()

    def rest():  # each frame let go once PIL has its copy: one copy in memory, not two
        while frames:
            yield frames.popleft()

    write_atomic(path, lambda fh: first.save(fh, format="GIF", save_all=True,
                                             append_images=rest(), duration=ms.tolist(),
                                             loop=0), binary=True)
    return path, len(rows), ms, step


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="python -m hybrid_vb.animate", description=plain(__doc__),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("result", type=Path, metavar="RESULT.npz",
                   help="a result.npz that smooth wrote")
    p.add_argument("--sequence", type=Path, required=True, metavar="SEQ.npz",
                   help="the sequence.npz the result was estimated from (its boxes, camera "
                   "and, when it has them, the truth; a MOT track file is made one with "
                   "python -m hybrid_vb.data import-mot)")
    p.add_argument("--out", type=Path, required=True, metavar="WALK.gif",
                   help="the animated GIF to write (missing folders are made)")
    p.add_argument("--every", type=int, default=None, metavar="K",
                   help=f"draw every K-th input frame (default: every frame up to "
                   f"{MAX_WALK_FPS} a second of walk, a 25 fps file every 3rd; at most "
                   f"{MAX_FRAMES} frames, each about {SECONDS_PER_FRAME:g} s and 0.4 MB "
                   f"to draw at --dpi 80; raised where frames would last under "
                   f"{MIN_FRAME_MS} ms, which GIF viewers do not honour)")
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="playback speed, 1 = real time (default), 2 = twice as fast")
    p.add_argument("--trail", type=float, default=4.0, metavar="SECONDS",
                   help="seconds of each track's path drawn behind it, and how long a track "
                   "without a box stays drawn (default 4)")
    p.add_argument("--frame", choices=("world", "camera"), default="world",
                   help="the right panel's frame: world = the first camera's ground frame, "
                   "the walk as a whole, each covariance with the drift in it (default); "
                   "camera = each frame's own camera at the origin looking along +x, the "
                   "tracks at rel_positions with their covariances (no drift: what a robot "
                   "steers by); camera needs a refine-on result (refine off writes no "
                   "rel_positions)")
    p.add_argument("--dpi", type=int, default=80, metavar="N",
                   help="resolution, 20 to 300: 80 (default) gives about 1100 x 420 pixels; "
                   "memory per frame grows as N squared")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar, no plan before a long drawing")
    return p


def run(args) -> int:
    from .errors import FormatError
    from .npzio import check_distinct
    from .sequence import load_result, load_sequence

    check_distinct([("--out", args.out)],
                   [("the result read", args.result), ("--sequence", args.sequence)])
    _check_name(args.out, f"--out {args.out}")
    _check_numbers(args.every, args.speed, args.trail, args.dpi)
    res = load_result(args.result)
    try:
        seq = load_sequence(args.sequence)
    except FormatError as exc:
        if args.sequence.suffix.lower() == ".npz" or not args.sequence.is_file():
            raise
        raise ConfigError(f"--sequence {exc}; a MOT track file becomes a sequence.npz with "
                          "python -m hybrid_vb.data import-mot first") from None
    path, n, ms, every = animate_result(
        seq, res, args.out, every=args.every, speed=args.speed, trail_s=args.trail,
        dpi=args.dpi, name=args.sequence.stem, progress=not args.quiet,
        relative=args.frame == "camera",
        _names=(f"--out {args.out}", f"--sequence {args.sequence}", str(args.result)))
    print(f"wrote {n} frames ({describe(ms, every)}) to {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from .errors import quiet_pipe

    quiet_pipe(argv)
    return run_cli(run, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
