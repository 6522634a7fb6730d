"""The drawing behind :mod:`hybrid_vb.animate`: one frame's two panels on a figure whose
layout is fixed (the same axes and legend on every frame, whatever the frame holds).

Frames: the image panel in pixels (u right, v down, so its y axis is inverted); the
bird's-eye panels in metres in a ground frame with x forward, y left and yaw about +z
counter-clockwise from +x (``geometry.transform_to(pose, p) = R^T (p - t)``).
"""

from __future__ import annotations

import math

import numpy as np

from .metrics import gt_in_first_camera
from .plots import ellipse_xy
from .sequence import Result, Sequence

__all__ = ["MIN_SPAN_M", "draw_frame", "field_of_view", "frame_context", "new_figure"]

#: the least span (m) of each bird's-eye axis: a walk without tracks, or a straight one, is
#: not drawn as a strip a few centimetres wide
MIN_SPAN_M = 4.0


def new_figure(seq: Sequence, dpi: int):
    """``(fig, axes)``: 14 x 5.2 inches at ``dpi``, the image panel on the left, the
    bird's-eye one on the right, margins fixed (room for the legend on the right)."""
    import matplotlib.pyplot as plt

    W, H = (float(v) for v in seq.image_size)
    fig, axes = plt.subplots(1, 2, figsize=(14, 5.2), dpi=dpi,
                             gridspec_kw={"width_ratios": [max(W / H, 1.0), 1.3]})
    fig.subplots_adjust(left=0.01, right=0.85, bottom=0.1, top=0.93, wspace=0.1)
    axes[1].set_anchor("E")  # next to the legend, whatever the walk's aspect
    return fig, axes


def field_of_view(seq: Sequence) -> tuple[float, float]:
    """``(left, right)`` half-angles (rad) of the image's width seen from the camera: left
    (+y) ``atan2(cx, fx)``, right ``atan2(W - cx, fx)``."""
    fx, cx = float(seq.intrinsics[0, 0]), float(seq.intrinsics[0, 2])
    return math.atan2(cx, fx), math.atan2(float(seq.image_size[0]) - cx, fx)


def _limits(points: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Fixed axis limits ``(lo (2,), hi (2,))`` m around ``points`` (each (..., 2)): each axis
    at least :data:`MIN_SPAN_M`, padded by 8 % of the larger span."""
    xy = np.concatenate([np.asarray(p, float).reshape(-1, 2) for p in points])
    xy = xy[np.isfinite(xy).all(1)]
    lo, hi = (xy.min(0), xy.max(0)) if xy.size else (np.zeros(2), np.zeros(2))
    mid, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 0.5 * MIN_SPAN_M)
    pad = 0.16 * float(half.max())
    return mid - half - pad, mid + half + pad


def _axes(ax, lims, xlabel: str, ylabel: str) -> None:
    ax.set_xlim(lims[0][0], lims[1][0])
    ax.set_ylim(lims[0][1], lims[1][1])
    ax.set_aspect("equal", "box")
    ax.grid(alpha=0.3)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)


def _draw_view(ax, seq: Sequence, t: int, ctx: dict) -> None:
    """The camera image at frame t (pixels, x right, y down): its boxes, each labelled with
    its track id (dropped ones dashed grey), the horizon."""
    from matplotlib.patches import Rectangle

    W, H = (int(v) for v in seq.image_size)
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)
    ax.set_aspect("equal", "box")
    ax.set_facecolor("0.97")
    ax.axhline(float(seq.intrinsics[1, 2]), color="0.6", lw=0.8, ls=":")
    for n in np.flatnonzero(np.isfinite(seq.boxes[t, :, 0])):
        u0, v0, u1, v1 = seq.boxes[t, n]
        kept = bool(ctx["obs"][t, n])
        col = ctx["colours"][n] if kept else "0.5"
        tid = int(seq.track_ids[n])
        ax.add_patch(Rectangle((u0, v0), u1 - u0, v1 - v0, fill=False, edgecolor=col, lw=1.2,
                               ls="-" if kept else "--", gid=f"box {tid}"))
        ax.text(u0, v0, str(tid), color=col, fontsize=7, va="bottom", clip_on=True)
    ax.set_xticks([])
    ax.set_yticks([])


def _track(ax, n: int, tid: int, path, p, C, ctx: dict, filled: bool, lw: float,
           alpha: float) -> None:
    """Track n (id ``tid``) at ``p`` (2,) m: its ``path`` (k, 2) behind it, a dot (filled
    where it has a box now), its id, its 2-sigma ellipse of ``C`` (2, 2) m^2."""
    col = ctx["colours"][n]
    ax.plot(path[:, 0], path[:, 1], "-", color=col, lw=0.9, alpha=0.8, gid=f"trail {tid}")
    ax.plot([p[0]], [p[1]], "o", ms=5, color=col, mfc=col if filled else "none",
            gid=f"track {tid}")
    ax.annotate(str(tid), (p[0], p[1]), xytext=(3, 3), textcoords="offset points", fontsize=6,
                color=col, gid=f"id {tid}")
    if np.isfinite(C).all():
        e = ellipse_xy(p, C)
        ax.plot(e[:, 0], e[:, 1], color=col, lw=lw, alpha=alpha, gid=f"ellipse {tid}")


def _truth(ax, g: np.ndarray) -> None:
    """The true positions ``g`` (k, 2) m as grey crosses, over the dots."""
    g = g[np.isfinite(g).all(1)]
    if g.size:
        ax.plot(g[:, 0], g[:, 1], "x", color="0.45", ms=4, zorder=4, gid="truth")


def _draw_birdseye(ax, seq: Sequence, res: Result, t: int, ctx: dict) -> None:
    """The bird's-eye view at frame t in the first camera's ground frame (metres)."""
    _axes(ax, ctx["lims"], "x [m] (first camera frame)", "y [m]")
    drawn, obs, gt, lo = ctx["drawn"][t], ctx["obs"], ctx["gt"], max(0, t - ctx["trail"])
    if gt is not None:
        ax.plot(gt[0][: t + 1, 0], gt[0][: t + 1, 1], "k-", lw=2, alpha=0.35)
        _truth(ax, gt[1][t][drawn])
    if ctx["refined"]:  # refine off: the network alone is the estimate
        ax.plot(res.raw_camera[: t + 1, 0], res.raw_camera[: t + 1, 1], "--",
                color="tab:orange", lw=1)
    ax.plot(res.camera[: t + 1, 0], res.camera[: t + 1, 1], "-", color="tab:blue", lw=2)
    x, y, yaw = (float(v) for v in res.camera[t])
    if np.isfinite([x, y, yaw]).all():
        _camera_marker(ax, seq, x, y, yaw, ctx["lims"])
        C = res.camera_cov[t, :2, :2]
        if np.isfinite(C).all() and np.any(C):
            e = ellipse_xy(res.camera[t, :2], C)
            ax.plot(e[:, 0], e[:, 1], color="tab:blue", lw=0.8, gid="camera ellipse")
    for n in np.flatnonzero(drawn):
        _track(ax, n, int(seq.track_ids[n]), res.positions[lo: t + 1, n], res.positions[t, n],
               res.positions_cov[t, n], ctx, bool(obs[t, n]), lw=0.5, alpha=0.35)


def _draw_relative(ax, seq: Sequence, res: Result, t: int, ctx: dict) -> None:
    """The camera-frame view at frame t: the camera at the origin looking along +x (metres,
    y left), each track drawn at ``rel_positions`` with ``rel_positions_cov`` (no drift
    term), its path behind it as the world estimate seen from this frame's camera."""
    from . import geometry as geo

    rel = np.asarray(res.extras["rel_positions"], float)
    rel_cov = np.asarray(res.extras["rel_positions_cov"], float)
    _axes(ax, ctx["lims"], "x [m] forward (this frame's camera)", "y [m] left")
    _camera_marker(ax, seq, 0.0, 0.0, 0.0, ctx["lims"])
    drawn, obs, lo = ctx["drawn"][t], ctx["obs"], max(0, t - ctx["trail"])
    if ctx["gt_rel"] is not None:
        _truth(ax, ctx["gt_rel"][t][drawn])
    pose_ok = bool(np.isfinite(res.camera[t]).all())
    for n in np.flatnonzero(drawn):
        path = (np.asarray(geo.transform_to(res.camera[t], res.positions[lo: t + 1, n]))
                if pose_ok else np.zeros((0, 2)))
        _track(ax, n, int(seq.track_ids[n]), path, rel[t, n], rel_cov[t, n], ctx,
               bool(obs[t, n]), lw=0.7, alpha=0.6)


def _camera_marker(ax, seq: Sequence, x: float, y: float, yaw: float, lims) -> None:
    """The camera at ``(x, y)`` m heading ``yaw`` rad: a triangle with a vertex along the
    heading and its field of view (:func:`field_of_view`) as a wedge."""
    span = float(np.max(np.asarray(lims[1]) - np.asarray(lims[0])))
    reach = min(10.0, 0.25 * span)  # the wedge is a direction, not a range
    left, right = field_of_view(seq)
    a = yaw + np.linspace(-right, left, 16)
    wedge = np.r_[[[x, y]], np.c_[x + reach * np.cos(a), y + reach * np.sin(a)]]
    ax.fill(wedge[:, 0], wedge[:, 1], color="tab:blue", alpha=0.07, lw=0, gid="field of view")
    # marker (3, 0, angle): a triangle with a vertex up (+y), turned angle degrees
    # counter-clockwise: yaw - 90 puts that vertex along the heading
    ax.plot([x], [y], marker=(3, 0, math.degrees(yaw) - 90), color="tab:blue", ms=10,
            ls="", gid="camera")


def _legend(ax, ctx: dict) -> None:
    """The legend of the bird's-eye panel: proxies, the same on every frame, in the colours
    drawn (the camera's ellipse blue, the tracks' in their own colours: grey here); the
    truth's crosses and the tracks' ellipses only where some track is drawn on some frame."""
    from matplotlib.lines import Line2D

    def line(label, **kw):
        return Line2D([], [], label=label, **kw)

    tracks = ctx["tracks"]
    truth = [line("pedestrians, truth", ls="", marker="x", color="0.45", ms=4)]
    if ctx["relative"]:
        handles = (truth if ctx["gt_rel"] is not None and tracks else []) + (
            [line("2 sigma, tracks (relative)", color="0.5", lw=0.7)] if tracks else [])
    else:
        handles = ([line("camera, truth", color="k", lw=2, alpha=0.35)]
                   if ctx["gt"] is not None else [])
        if ctx["refined"]:
            handles.append(line("camera, network alone", ls="--", color="tab:orange", lw=1))
        handles.append(line(f"camera, {'refined' if ctx['refined'] else 'estimate'}",
                            color="tab:blue", lw=2))
        handles += ((truth if ctx["gt"] is not None and tracks else [])
                    + [line("2 sigma, camera", color="tab:blue", lw=0.8)]
                    + ([line("2 sigma, tracks", color="0.5", lw=0.5)] if tracks else []))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7,
              frameon=False)


def draw_frame(fig, axes, seq: Sequence, res: Result, t: int, ctx: dict) -> None:
    """Draw frame t on ``axes`` (the figure's two, cleared first; ``ctx``:
    :func:`frame_context`). Each track's artists carry its id in their gid (``box ID``,
    ``track ID``, ``trail ID``, ``ellipse ID``, ``id ID``)."""
    for ax in axes:
        ax.cla()
    _draw_view(axes[0], seq, t, ctx)
    (_draw_relative if ctx["relative"] else _draw_birdseye)(axes[1], seq, res, t, ctx)
    fid = "" if seq.frame_ids is None else f", frame id {int(seq.frame_ids[t])}"
    n_box = int(ctx["obs"][t].sum())
    axes[0].set_title(f"camera view: t = {t * seq.dt:.1f} s (frame {t}{fid}), "
                      f"{n_box} box{'' if n_box == 1 else 'es'}", fontsize=9)
    where = "from the camera" if ctx["relative"] else "bird's-eye view"
    key = " (filled: seen now, hollow: predicted)" if ctx["tracks"] else ", no pedestrian track"
    axes[1].set_title(f"{ctx['name']}: {where}{key}", fontsize=9)
    _legend(axes[1], ctx)


def frame_context(seq: Sequence, res: Result, trail_s: float = 4.0, relative: bool = False,
                  name: str | None = None) -> dict:
    """What :func:`draw_frame` needs besides the frame: the boxes kept (``obs`` (T, N)
    bool), each track's last frame with a box (``last_seen`` (T, N), -1 before its first),
    the tracks drawn (``drawn`` (T, N) bool: a box within the trail and a position there),
    the truth in the first camera's frame (``gt``: (T, 3), (T, N, 2)) and seen from each
    true camera (``gt_rel`` (T, N, 2)), whether any track is drawn on any frame (``tracks``),
    the fixed axis limits (m), the trail in frames, each track's colour."""
    import matplotlib.pyplot as plt

    from . import geometry as geo

    obs = np.asarray(res.extras.get("observed", seq.observed), bool)
    idx = np.where(obs, np.arange(seq.T)[:, None], -1)
    last_seen = np.maximum.accumulate(idx, axis=0) if seq.N else idx
    trail = int(math.ceil(trail_s / float(seq.dt)))
    gt = gt_in_first_camera(seq) if seq.has_ground_truth else None
    gt_rel = None if gt is None else np.asarray(geo.transform_to(gt[0][:, None], gt[1]))
    where = np.asarray(res.extras["rel_positions"], float) if relative else res.positions
    drawn = ((last_seen >= 0) & (np.arange(seq.T)[:, None] - last_seen <= trail)
             & np.isfinite(where).all(-1))
    refined = str(res.extras.get("refine", "on")) == "on"
    if relative:
        pts = [np.zeros((1, 2)), where[drawn]] + ([gt_rel[drawn]] if gt is not None else [])
    else:
        pts = [res.camera[:, :2], where[drawn]] + ([res.raw_camera[:, :2]] if refined else [])
        pts += [gt[0][:, :2], gt[1][drawn]] if gt is not None else []
    cmap = plt.get_cmap("tab20")
    return {"obs": obs, "last_seen": last_seen, "drawn": drawn, "gt": gt, "gt_rel": gt_rel,
            "relative": relative, "refined": refined, "tracks": bool(drawn.any()),
            "lims": _limits(pts), "trail": trail,
            "colours": [cmap(n % 20) for n in range(seq.N)],
            "name": seq.scene or name or "sequence"}
