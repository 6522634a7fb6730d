"""``python -m hybrid_vb.animate RESULT.npz --sequence SEQ.npz --out walk.gif``: the estimate
frame by frame, as an animated GIF.

Each frame shows, on the left, what the camera saw at that frame (the input's boxes in the
image, one colour per track, the horizon where a level camera has it: the principal point's
row) and, on the right, the bird's-eye view the estimator made of it (the first camera's
ground frame, metres): the camera's path so far (refined solid, network alone dashed, truth
grey when the sequence has it), its pose now with the field of view and its 2-sigma ellipse,
and each track's recent path with its 2-sigma ellipse: a filled dot where the track has a box
at that frame, a hollow one where it is only predicted (out of view, occluded, its box
dropped); a track unseen for longer than ``--trail`` seconds is no longer drawn. The truth's
positions at that frame are grey crosses. The colours are :mod:`hybrid_vb.plots`'s.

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

from .cli_text import plain
from .errors import ConfigError, run_cli
from .metrics import gt_in_first_camera
from .plots import ellipse_xy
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
    seconds (the last one for ``every * dt``), played ``speed`` times as fast. A GIF stores
    delays in units of 10 ms, so ``ms`` are multiples of 10 whose running sum is each frame's
    true end rounded to 10 ms: the playing time never drifts more than 5 ms (a 30 fps file
    plays 30, 40, 30, ... ms, not 30 ms flat, 11 % fast).

    ``every`` None (the default): every frame up to :data:`MAX_WALK_FPS` a second of walk (a
    25 fps file: every 3rd) and at most :data:`MAX_FRAMES` frames; either way the step is
    raised until no frame would last under :data:`MIN_FRAME_MS` (25 fps at ``speed`` 4: every
    2nd). Refused (:class:`~hybrid_vb.errors.ConfigError`, one line): ``every`` < 1, ``speed``
    not finite and > 0, a frame over :data:`GIF_MAX_MS`, a given ``every`` that draws over
    :data:`MAX_FRAMES` frames."""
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
    if k * step_ms > GIF_MAX_MS:
        raise ConfigError(f"--speed {speed:g} with --every {k}: a frame would play for "
                          f"{k * step_ms / 1000:.4g} s, over a GIF's longest "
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
    ends = np.append(rows[1:] - rows[0], rows[-1] - rows[0] + k) * step_ms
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


def _extent(seq: Sequence, res: Result, gt) -> tuple[np.ndarray, np.ndarray]:
    """Fixed axis limits ``(lo, hi)`` of the bird's-eye panel: every camera path and every
    position drawn, padded."""
    obs = np.asarray(res.extras.get("observed", seq.observed), bool)
    pts = [res.camera[:, :2], res.raw_camera[:, :2], res.positions[obs]]
    if gt is not None:
        pts += [gt[0][:, :2], gt[1][obs]]
    xy = np.concatenate([np.asarray(p, float).reshape(-1, 2) for p in pts])
    xy = xy[np.isfinite(xy).all(1)]
    if not xy.size:
        return np.array([-5.0, -5.0]), np.array([5.0, 5.0])
    lo, hi = xy.min(0), xy.max(0)
    pad = 0.08 * max(float((hi - lo).max()), 2.0)
    return lo - pad, hi + pad


def _draw_view(ax, seq: Sequence, t: int, obs_t: np.ndarray, cmap) -> None:
    """The camera image at frame t: its boxes (dropped ones dashed grey), the horizon."""
    W, H = (int(v) for v in seq.image_size)
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)
    ax.set_aspect("equal", "box")
    ax.set_facecolor("0.97")
    ax.axhline(float(seq.intrinsics[1, 2]), color="0.6", lw=0.8, ls=":")
    for n in np.flatnonzero(np.isfinite(seq.boxes[t, :, 0])):
        u0, v0, u1, v1 = seq.boxes[t, n]
        kept = bool(obs_t[n])
        col = cmap(n % 20) if kept else "0.5"
        ax.add_patch(_rect(u0, v0, u1 - u0, v1 - v0, col, "-" if kept else "--"))
        ax.text(u0, v0, str(int(seq.track_ids[n])), color=col, fontsize=7, va="bottom",
                clip_on=True)
    ax.set_xticks([])
    ax.set_yticks([])


def _rect(x, y, w, h, col, ls):
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), w, h, fill=False, edgecolor=col, lw=1.2, ls=ls)


def _draw_birdseye(ax, seq: Sequence, res: Result, t: int, gt, obs: np.ndarray,
                   last_seen: np.ndarray, trail: int, lims, cmap) -> None:
    """The bird's-eye view at frame t (see the module's docstring)."""
    ax.set_xlim(lims[0][0], lims[1][0])
    ax.set_ylim(lims[0][1], lims[1][1])
    ax.set_aspect("equal", "box")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m] (first camera frame)")
    ax.set_ylabel("y [m]")
    # the tracks drawn: a box within the trail and a position at t
    drawn = (last_seen >= 0) & (t - last_seen <= trail) & np.isfinite(res.positions[t]).all(1)
    if gt is not None:
        ax.plot(gt[0][: t + 1, 0], gt[0][: t + 1, 1], "k-", lw=2, alpha=0.35,
                label="camera, truth")
        g = gt[1][t][drawn]
        g = g[np.isfinite(g).all(1)]
        if g.size:
            ax.plot(g[:, 0], g[:, 1], "x", color="0.45", ms=4, label="pedestrians, truth")
    ax.plot(res.raw_camera[: t + 1, 0], res.raw_camera[: t + 1, 1], "--", color="tab:orange",
            lw=1, label="camera, network alone")
    refined = str(res.extras.get("refine", "on")) == "on"
    ax.plot(res.camera[: t + 1, 0], res.camera[: t + 1, 1], "-", color="tab:blue", lw=2,
            label=f"camera, {'refined' if refined else 'estimate'}")
    x, y, yaw = (float(v) for v in res.camera[t])
    if np.isfinite([x, y, yaw]).all():
        _camera_marker(ax, seq, x, y, yaw, lims)
        C = res.camera_cov[t, :2, :2]
        if np.isfinite(C).all() and np.any(C):
            e = ellipse_xy(res.camera[t, :2], C)
            ax.plot(e[:, 0], e[:, 1], color="tab:blue", lw=0.8, label="2 sigma")
    for n in np.flatnonzero(drawn):
        col = cmap(n % 20)
        lo = max(0, t - trail)
        path = res.positions[lo: t + 1, n]
        ax.plot(path[:, 0], path[:, 1], "-", color=col, lw=0.9, alpha=0.8)
        p = res.positions[t, n]
        ax.plot([p[0]], [p[1]], "o", ms=5, color=col, mfc=col if obs[t, n] else "none")
        C = res.positions_cov[t, n]
        if np.isfinite(C).all():
            e = ellipse_xy(p, C)
            ax.plot(e[:, 0], e[:, 1], color=col, lw=0.5, alpha=0.35)


def _relative_extent(seq: Sequence, res: Result, gt_rel) -> tuple[np.ndarray, np.ndarray]:
    """Fixed axis limits of the camera-frame panel: the camera and every relative position
    drawn (estimate and truth), padded."""
    obs = np.asarray(res.extras.get("observed", seq.observed), bool)
    pts = [np.zeros((1, 2)), np.asarray(res.extras["rel_positions"], float)[obs]]
    if gt_rel is not None:
        pts.append(gt_rel[obs])
    xy = np.concatenate(pts)
    xy = xy[np.isfinite(xy).all(1)]
    lo, hi = xy.min(0), xy.max(0)
    pad = 0.08 * max(float((hi - lo).max()), 2.0)
    return lo - pad, hi + pad


def _draw_relative(ax, seq: Sequence, res: Result, t: int, ctx: dict) -> None:
    """The camera-frame view at frame t: the camera at the origin looking along +x, each
    track drawn at ``rel_positions`` with ``rel_positions_cov`` (no drift term), its path
    behind it as the world estimate seen from this frame's camera."""
    from . import geometry as geo

    lims, trail, cmap, obs = ctx["lims"], ctx["trail"], ctx["cmap"], ctx["obs"]
    last_seen = ctx["last_seen"][t]
    rel = np.asarray(res.extras["rel_positions"], float)
    rel_cov = np.asarray(res.extras["rel_positions_cov"], float)
    ax.set_xlim(lims[0][0], lims[1][0])
    ax.set_ylim(lims[0][1], lims[1][1])
    ax.set_aspect("equal", "box")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m] forward (this frame's camera)")
    ax.set_ylabel("y [m] left")
    _camera_marker(ax, seq, 0.0, 0.0, 0.0, lims)
    drawn = (last_seen >= 0) & (t - last_seen <= trail) & np.isfinite(rel[t]).all(1)
    if ctx["gt_rel"] is not None:
        g = ctx["gt_rel"][t][drawn]
        g = g[np.isfinite(g).all(1)]
        if g.size:
            ax.plot(g[:, 0], g[:, 1], "x", color="0.45", ms=4, label="pedestrians, truth")
    lo = max(0, t - trail)
    for n in np.flatnonzero(drawn):
        col = cmap(n % 20)
        if np.isfinite(res.camera[t]).all():
            path = np.asarray(geo.transform_to(res.camera[t], res.positions[lo: t + 1, n]))
            ax.plot(path[:, 0], path[:, 1], "-", color=col, lw=0.9, alpha=0.8)
        p = rel[t, n]
        ax.plot([p[0]], [p[1]], "o", ms=5, color=col, mfc=col if obs[t, n] else "none")
        C = rel_cov[t, n]
        if np.isfinite(C).all():
            e = ellipse_xy(p, C)
            ax.plot(e[:, 0], e[:, 1], color=col, lw=0.7, alpha=0.6,
                    label="2 sigma (relative)" if n == np.flatnonzero(drawn)[0] else None)


def _camera_marker(ax, seq: Sequence, x: float, y: float, yaw: float, lims) -> None:
    """The camera at ``(x, y)`` heading ``yaw``: a triangle and its field of view."""
    span = float(np.max(np.asarray(lims[1]) - np.asarray(lims[0])))
    reach = min(10.0, 0.25 * span)  # the wedge is a direction, not a range
    half = math.atan2(0.5 * float(seq.image_size[0]), float(seq.intrinsics[0, 0]))
    a = yaw + np.linspace(-half, half, 16)
    wedge = np.r_[[[x, y]], np.c_[x + reach * np.cos(a), y + reach * np.sin(a)]]
    ax.fill(wedge[:, 0], wedge[:, 1], color="tab:blue", alpha=0.07, lw=0)
    ax.plot([x], [y], marker=(3, 0, math.degrees(yaw) - 90), color="tab:blue", ms=10)


def draw_frame(fig, axes, seq: Sequence, res: Result, t: int, ctx: dict) -> None:
    """Draw frame t on ``axes`` (the figure's two, cleared first)."""
    for ax in axes:
        ax.cla()
    _draw_view(axes[0], seq, t, ctx["obs"][t], ctx["cmap"])
    if ctx["relative"]:
        _draw_relative(axes[1], seq, res, t, ctx)
    else:
        _draw_birdseye(axes[1], seq, res, t, ctx["gt"], ctx["obs"], ctx["last_seen"][t],
                       ctx["trail"], ctx["lims"], ctx["cmap"])
    fid = "" if seq.frame_ids is None else f", frame id {int(seq.frame_ids[t])}"
    n_box = int(ctx["obs"][t].sum())
    axes[0].set_title(f"camera view: t = {t * seq.dt:.1f} s (frame {t}{fid}), "
                      f"{n_box} box{'' if n_box == 1 else 'es'}", fontsize=9)
    where = "from the camera" if ctx["relative"] else "bird's-eye view"
    axes[1].set_title(f"{ctx['name']}: {where} (filled: seen now, hollow: predicted)",
                      fontsize=9)
    axes[1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)


def frame_context(seq: Sequence, res: Result, trail_s: float = 4.0, relative: bool = False,
                  name: str | None = None) -> dict:
    """What :func:`draw_frame` needs besides the frame: each track's last frame with a box
    (``last_seen`` (T, N), -1 before its first), the truth in the first camera's frame (``gt``)
    and seen from each true camera (``gt_rel`` (T, N, 2)), the fixed axis limits, the trail
    in frames, the colours."""
    import matplotlib.pyplot as plt

    from . import geometry as geo

    obs = np.asarray(res.extras.get("observed", seq.observed), bool)
    idx = np.where(obs, np.arange(seq.T)[:, None], -1)
    last_seen = np.maximum.accumulate(idx, axis=0) if seq.N else idx
    gt = gt_in_first_camera(seq) if seq.has_ground_truth else None
    gt_rel = None if gt is None else np.asarray(geo.transform_to(gt[0][:, None], gt[1]))
    return {"obs": obs, "last_seen": last_seen, "gt": gt, "gt_rel": gt_rel,
            "relative": relative,
            "lims": _relative_extent(seq, res, gt_rel) if relative else _extent(seq, res, gt),
            "trail": int(math.ceil(trail_s / float(seq.dt))), "cmap": plt.get_cmap("tab20"),
            "name": seq.scene or name or "sequence"}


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
                   relative: bool = False) -> tuple[Path, int, np.ndarray, int]:
    """Write an animated GIF of ``res`` (the estimate of ``seq``) to ``path``; returns
    ``(path, frames drawn, ms (F,) int: each frame's duration, the step: every how many input
    frames one was drawn)``.

    ``every``, ``speed``: :func:`frame_plan` (``every`` None: up to 10 frames a second of
    walk); ``trail_s``: seconds of each track's past drawn
    (and how long a track unseen stays drawn); ``dpi``: 80 gives about 1100 x 420 pixels;
    ``relative``: the right panel in each frame's camera frame (``rel_positions`` with their
    covariances, which hold no drift term) instead of the world frame; ``progress``: a
    progress bar, and the plan on stderr before a long drawing.
    A result made from other inputs than ``seq`` (its ``input_digest``), a ``path`` not ending
    in ``.gif`` and bad numbers are refused (:class:`~hybrid_vb.errors.ConfigError`, one line)
    before any drawing."""
    from .input_digest import check_made_from

    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ConfigError(f"{path}: an animation is written as a GIF; give a name ending in "
                          ".gif")
    if not (math.isfinite(trail_s) and trail_s >= 0):
        raise ConfigError(f"--trail must be a finite number of seconds >= 0, got {trail_s}")
    if not 20 <= dpi <= 300:
        raise ConfigError(f"--dpi must be between 20 and 300, got {dpi}")
    if seq.T != res.T or not np.array_equal(seq.track_ids, res.track_ids):
        raise ConfigError(f"{name or 'the sequence'}: T={seq.T} and {seq.N} track ids do not "
                          f"match the result's T={res.T} and {res.N} track ids")
    check_made_from(res, seq, "result", name or "the sequence")
    if relative and ("rel_positions" not in res.extras or "rel_positions_cov" not in res.extras):
        raise ConfigError(f"{name or 'the result'}: the camera-frame view needs the result's "
                          "rel_positions (a refine-on result smooth wrote)")
    rows, ms, step = frame_plan(seq.T, float(seq.dt), every, speed)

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
    W, H = (float(v) for v in seq.image_size)
    fig, axes = plt.subplots(1, 2, figsize=(14, 5.2), dpi=dpi,
                             gridspec_kw={"width_ratios": [max(W / H, 1.0), 1.3]})
    frames = deque()
    try:
        for t in tqdm(rows, desc="frames", unit="frame", disable=not progress, leave=False):
            draw_frame(fig, axes, seq, res, int(t), ctx)
            if t == rows[0]:
                fig.tight_layout()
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
    p = argparse.ArgumentParser(prog="python -m hybrid_vb.animate", description=plain(__doc__),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("result", type=Path, metavar="RESULT.npz",
                   help="a result.npz that smooth wrote")
    p.add_argument("--sequence", type=Path, required=True, metavar="SEQ.npz",
                   help="the sequence.npz the result was estimated from (its boxes, camera "
                   "and, when it has them, the truth)")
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
                   "steers by)")
    p.add_argument("--dpi", type=int, default=80,
                   help="resolution: 80 (default) gives about 1100 x 420 pixels")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def run(args) -> int:
    from .npzio import check_distinct, check_writable
    from .sequence import load_result, load_sequence

    check_distinct([("--out", args.out)],
                   [("the result read", args.result), ("--sequence", args.sequence)])
    check_writable(args.out.parent, f"--out {args.out}")
    res = load_result(args.result)
    seq = load_sequence(args.sequence)
    if seq.T != res.T or not np.array_equal(seq.track_ids, res.track_ids):
        raise ConfigError(f"--sequence {args.sequence}: T={seq.T} and {seq.N} track ids do "
                          f"not match {args.result}'s T={res.T} and {res.N} track ids")
    from .input_digest import check_made_from

    check_made_from(res, seq, str(args.result), f"--sequence {args.sequence}")
    path, n, ms, every = animate_result(seq, res, args.out, every=args.every, speed=args.speed,
                                        trail_s=args.trail, dpi=args.dpi,
                                        name=args.sequence.stem, progress=not args.quiet,
                                        relative=args.frame == "camera")
    print(f"wrote {n} frames ({describe(ms, every)}) to {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from .errors import quiet_pipe

    quiet_pipe(argv)
    return run_cli(run, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
