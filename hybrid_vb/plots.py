"""Plots of a result: camera and pedestrian trajectories over the ground truth, with 2-sigma
covariance ellipses (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .metrics import gt_in_first_camera
from .sequence import Result, Sequence


def ellipse_xy(mean: np.ndarray, cov: np.ndarray, k: float = 2.0, n: int = 48) -> np.ndarray:
    """Points (n, 2) of the k-sigma ellipse of a 2x2 covariance around ``mean``."""
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    w = np.sqrt(np.clip(w, 0.0, None))
    a = np.linspace(0, 2 * np.pi, n)
    circle = np.stack([np.cos(a), np.sin(a)], 1)
    return mean + k * (circle * w) @ V.T


def plot_result(seq: Sequence, res: Result, path: Path, camera_ellipses: int = 4,
                name: str | None = None) -> Path:
    """Write a PNG (atomically) of :func:`draw_result`'s figure; returns ``path``. A ``path``
    not ending in ``.png`` (any case) and a result made from other inputs than ``seq`` (its
    ``input_digest``) are refused (:class:`~hybrid_vb.errors.ConfigError`, one line) before
    any drawing."""
    from .errors import ConfigError
    from .input_digest import check_made_from

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ConfigError(f"{path}: a plot is written as a PNG; give a name ending in .png")
    check_made_from(res, seq, "result", name or "the sequence")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .npzio import write_atomic

    fig = draw_result(seq, res, camera_ellipses, name)
    try:
        return write_atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=110),
                            binary=True)
    finally:
        plt.close(fig)


def _read_odometry(seq: Sequence, res: Result) -> bool:
    """Whether the run that made ``res`` read odometry readings: it wrote its dead reckoning
    (``odometry_camera``, all NaN for a gyroscope's turns alone) and, where ``seq`` holds the
    readings, at least one of them has a finite value the run kept (implausible rows are
    dropped, :func:`~hybrid_vb.stream_checks.gate_file_odometry`)."""
    if "odometry_camera" not in res.extras:
        return False
    if seq.odometry is None:
        return True
    from .stream_checks import implausible

    odo = np.asarray(seq.odometry, float)
    return bool(np.isfinite(odo[~implausible(odo, float(seq.dt))]).any())


def _estimate_words(res: Result, refined: bool) -> str:
    """Which estimate the result holds, in words: ``network alone`` (refine off), else its
    ``estimate_kind``'s: ``batch estimate``, ``online estimate``, ``fixed-lag smoothed
    estimate``; ``, one-step`` added for the one-step protocol's."""
    kind = res.estimate_kind
    words = ("network alone" if not refined
             else f"{'fixed-lag smoothed' if kind == 'smoothed' else kind} estimate")
    return words + (", one-step" if res.protocol == "one-step" else "")


def draw_result(seq: Sequence, res: Result, camera_ellipses: int = 4, name: str | None = None):
    """A matplotlib figure: left, the whole scene (camera and tracks); right, the camera alone.

    Readable at a glance: on the left each track's 2-sigma ellipse at its last estimated frame
    only, the axes fitting the trajectories (not the ellipses); on the right the camera's at
    ``camera_ellipses`` evenly spaced estimated frames. The network alone's camera is drawn
    beside a refined one only (refine off, it is the estimate). With full odometry readings (the
    result's ``odometry_camera``, dead reckoning) that trajectory is drawn too; the refined
    camera is labelled "with odometry" whenever the run read any (:func:`_read_odometry`: a
    gyroscope's turns alone too, which have no dead reckoning). The left panel's title names
    ``seq.scene``, else ``name`` (smooth gives the file's), and which estimate is drawn
    (:func:`_estimate_words`); it speaks of tracks and of the truth's dots only where they are
    drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 6))
    obs = seq.observed
    gt = gt_in_first_camera(seq) if seq.has_ground_truth else None
    est_rows = np.flatnonzero(np.asarray(res.extras.get("keyframe", np.ones(res.T, bool))))
    cam_rows = est_rows[np.unique(np.linspace(0, est_rows.size - 1, camera_ellipses + 1)
                                  .round().astype(int))[1:]]
    refined = str(res.extras.get("refine", "on")) == "on"
    with_odo = refined and _read_odometry(seq, res)  # the label: what the graph had
    odo = res.extras.get("odometry_camera")  # smooth's dead reckoning, with full readings
    odo = np.asarray(odo, float) if odo is not None and np.isfinite(odo).all() else None
    tracks = 0  # tracks drawn
    for ax, show_peds in zip(axes, (True, False)):
        pts = [res.camera[:, :2]] + ([res.raw_camera[:, :2]] if refined else [])
        if gt is not None:
            ax.plot(gt[0][:, 0], gt[0][:, 1], "k-", lw=2, alpha=0.5, label="camera, truth")
            pts.append(gt[0][:, :2])
            if show_peds:
                for n in range(seq.N):
                    m = obs[:, n]
                    ax.plot(gt[1][m, n, 0], gt[1][m, n, 1], ".", color="0.6", ms=3,
                            label="pedestrians, truth" if n == 0 else None)
        if refined:  # refine off: the network alone is the estimate, drawn below
            ax.plot(res.raw_camera[:, 0], res.raw_camera[:, 1], "--", color="tab:orange",
                    label="camera, network alone")
        if odo is not None:
            ax.plot(odo[:, 0], odo[:, 1], ":", color="tab:green", lw=2,
                    label="camera, odometry alone (dead reckoning)")
            pts.append(odo[:, :2])
        ax.plot(res.camera[:, 0], res.camera[:, 1], "-", color="tab:blue", lw=2,
                label=f"camera, {'refined' if refined else 'estimate'}"
                      f"{' with odometry' if with_odo else ''}")
        for t in cam_rows if not show_peds else ():
            C = res.camera_cov[t, :2, :2]
            if np.isfinite(C).all() and np.any(C):
                e = ellipse_xy(res.camera[t, :2], C)
                ax.fill(e[:, 0], e[:, 1], color="tab:blue", alpha=0.08, lw=0)
                ax.plot(e[:, 0], e[:, 1], color="tab:blue", lw=0.8,
                        label="camera, 2 sigma" if t == cam_rows[0] else None)
                pts.append(e)
        if show_peds:
            cmap = plt.get_cmap("tab20")
            for n in range(seq.N):
                m = obs[:, n] & np.isfinite(res.positions[:, n, 0])
                if not m.any():
                    continue
                tracks += 1
                col = cmap(n % 20)
                ax.plot(res.positions[m, n, 0], res.positions[m, n, 1], ".-", color=col, ms=3,
                        lw=0.8)
                pts.append(res.positions[m, n])
                t = np.flatnonzero(m)[-1]
                C = res.positions_cov[t, n]
                if np.isfinite(C).all():
                    e = ellipse_xy(res.positions[t, n], C)
                    ax.plot(e[:, 0], e[:, 1], color=col, lw=0.6, alpha=0.6)
        xy = np.concatenate([p.reshape(-1, 2) for p in pts])
        xy = xy[np.isfinite(xy).all(1)]
        if xy.size:
            lo, hi = xy.min(0), xy.max(0)
            pad = 0.08 * max(float((hi - lo).max()), 2.0)
            ax.set_xlim(lo[0] - pad, hi[0] + pad)
            ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal", "box")
        ax.set_xlabel("x [m] (first camera frame)")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
    dots = gt is not None and bool(obs.any())  # the truth's pedestrians drawn
    if tracks:
        over = " over the truth (grey dots)" if dots else ""
        what = f"tracks (lines){over}, 2-sigma at their ends"
    else:
        what = f"no pedestrian track{' (grey dots: the truth)' if dots else ''}"
    axes[0].set_title(f"{seq.scene or name or 'sequence'}, {_estimate_words(res, refined)}: "
                      f"{what}", fontsize=10)
    axes[1].set_title("camera trajectory, 2-sigma ellipses", fontsize=10)
    # below the axes: a straight walk fills its flat panel, and a legend inside would hide it
    # (the pad in font sizes, clear of the tick labels and the x label whatever the height)
    leg = axes[1].legend(loc="upper center", bbox_to_anchor=(0.5, 0.0), borderaxespad=4.5,
                         ncol=2, fontsize=8, frameon=False)
    fig.tight_layout()
    _keep_in(fig, leg)
    return fig


def _keep_in(fig, leg, pad_px: float = 4.0) -> None:
    """Raise the panels' lower edge (``tight_layout``'s ``rect``) until the legend ``leg``
    ends at least ``pad_px`` above the figure's: ``tight_layout`` places the axes before their
    equal aspect shrinks them, so under a near-square panel (a short walk, a camera barely
    moving) the legend would end below the figure. A figure whose legend fits is left as
    it is."""
    bottom = 0.0
    for _ in range(4):
        fig.draw_without_rendering()  # the axes shrunk to their aspect, the legend placed
        short = pad_px - leg.get_window_extent().y0
        if short <= 0 or bottom >= 0.5:
            return
        bottom = min(bottom + short / fig.bbox.height, 0.5)
        fig.tight_layout(rect=(0.0, bottom, 1.0, 1.0))
