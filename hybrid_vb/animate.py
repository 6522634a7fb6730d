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
input frame or every ``--every``-th. It is written atomically (a temporary file, then
``os.replace``). ``python -m hybrid_vb.smooth FILE --animate walk.gif`` writes the same for
its first input with the defaults.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from .cli_text import plain
from .errors import ConfigError, run_cli
from .metrics import gt_in_first_camera
from .plots import ellipse_xy
from .sequence import Result, Sequence

__all__ = ["MIN_FRAME_MS", "animate_result", "draw_frame", "frame_context", "frame_plan", "main"]

#: the shortest frame a GIF viewer honours (browsers show shorter ones at 100 ms): frames
#: closer in time than this are thinned
MIN_FRAME_MS = 20


def frame_plan(T: int, dt: float, every: int = 1, speed: float = 1.0) -> tuple[np.ndarray, int]:
    """``(rows, ms)``: the frames to draw and each one's duration in milliseconds.

    Every ``every``-th of the ``T`` input frames (the last one always), each shown for
    ``every * dt / speed`` seconds; where that is under :data:`MIN_FRAME_MS` the step is
    raised until it is not (a 25 fps file at ``speed`` 2: every second frame, 80 ms)."""
    if every < 1:
        raise ConfigError(f"--every must be an integer >= 1, got {every}")
    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"--speed must be a finite number > 0, got {speed}")
    step_ms = 1000.0 * dt / speed
    while every * step_ms < MIN_FRAME_MS:
        every += 1
    rows = np.arange(0, T, every)
    if rows[-1] != T - 1:
        rows = np.append(rows, T - 1)
    return rows, int(round(every * step_ms))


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


def animate_result(seq: Sequence, res: Result, path, every: int = 1, speed: float = 1.0,
                   trail_s: float = 4.0, dpi: int = 80, name: str | None = None,
                   progress: bool = False, relative: bool = False) -> tuple[Path, int, int]:
    """Write an animated GIF of ``res`` (the estimate of ``seq``) to ``path``; returns
    ``(path, frames drawn, ms per frame)``.

    ``every``, ``speed``: :func:`frame_plan`; ``trail_s``: seconds of each track's past drawn
    (and how long a track unseen stays drawn); ``dpi``: 80 gives about 1100 x 420 pixels;
    ``relative``: the right panel in each frame's camera frame (``rel_positions`` with their
    covariances, which hold no drift term) instead of the world frame.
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
    rows, ms = frame_plan(seq.T, float(seq.dt), every, speed)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image
    from tqdm import tqdm

    from .npzio import write_atomic

    ctx = frame_context(seq, res, trail_s, relative, name)
    W, H = (float(v) for v in seq.image_size)
    fig, axes = plt.subplots(1, 2, figsize=(14, 5.2), dpi=dpi,
                             gridspec_kw={"width_ratios": [max(W / H, 1.0), 1.3]})
    frames = []
    try:
        for t in tqdm(rows, desc="frames", unit="frame", disable=not progress, leave=False):
            draw_frame(fig, axes, seq, res, int(t), ctx)
            if t == rows[0]:
                fig.tight_layout()
            fig.canvas.draw()
            rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
            frames.append(Image.fromarray(rgb).convert("P", palette=Image.Palette.ADAPTIVE))
    finally:
        plt.close(fig)
    write_atomic(path, lambda fh: frames[0].save(fh, format="GIF", save_all=True,
                                                 append_images=frames[1:], duration=ms,
                                                 loop=0), binary=True)
    return path, len(frames), ms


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
    p.add_argument("--every", type=int, default=1, metavar="K",
                   help="draw every K-th input frame (default 1; raised where frames would "
                   f"last under {MIN_FRAME_MS} ms, which GIF viewers do not honour)")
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
    path, n, ms = animate_result(seq, res, args.out, every=args.every, speed=args.speed,
                                 trail_s=args.trail, dpi=args.dpi, name=args.sequence.stem,
                                 progress=not args.quiet, relative=args.frame == "camera")
    print(f"wrote {n} frames ({ms} ms each) to {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from .errors import quiet_pipe

    quiet_pipe(argv)
    return run_cli(run, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
