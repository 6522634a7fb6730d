"""The camera a run sees through (:class:`Camera`) and each track's height from its boxes
(:class:`TrackHeights`): what the reprojection factors need besides the boxes."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from .smoother import clipped_bottom

HEIGHT_BOUNDS = (1.2, 2.2)  # m, plausible pedestrian heights
MIN_FOOT_ROW = 2.0  # px below the horizon for a usable height estimate
HEIGHT_PRIOR_STD = 0.07  # m, spread of true heights around the assumed one (no box yet)
HEIGHT_FLOOR_STD = 0.02  # m, what the boxes can never pin down better
MAX_HEIGHT_SAMPLES = 500  # boxes per track the height median keeps (200 s of a 0.4 s step)


@dataclass(frozen=True)
class Camera:
    """The camera of a run: ``intrinsics`` (3, 3) px, ``image_size`` ``[width, height]`` px,
    ``camera_height`` and ``pedestrian_height`` (m); a :class:`~hybrid_vb.sequence.Sequence`
    has the same attributes."""

    intrinsics: np.ndarray
    image_size: np.ndarray
    camera_height: float
    pedestrian_height: float


class TrackHeights:
    """Online per-track height (m) from box extents: ``h = camera_height * (v_max - v_min) /
    (v_max - cy)`` (the feet are on the ground), median over the track's last
    :data:`MAX_HEIGHT_SAMPLES` usable boxes (a foot below the horizon, a bottom edge not on the
    image's border; all of them in any ETH/UCY-length sequence; the
    cap bounds a live stream's memory), clamped; the assumed height until a usable box is
    seen. ``camera``: a :class:`Camera` or a sequence."""

    def __init__(self, camera):
        self.cam_h = camera.camera_height
        self.cy = camera.intrinsics[1, 2]
        self.rows = float(camera.image_size[1])
        self.default = camera.pedestrian_height
        self.samples: dict[int, deque[float]] = {}

    def observe(self, n: int, box: np.ndarray, cut: bool | None = None) -> None:
        """One box of track n; ``cut``: whether the image's bottom border cut it, where that
        was judged on the box as the camera drew it (None: by :func:`clipped_bottom`)."""
        below = box[3] - self.cy
        # a bottom edge on the image's border may be the border's (smoother.clipped_bottom)
        if cut is None:
            cut = clipped_bottom(box, self.rows)
        if below > MIN_FOOT_ROW and not cut:
            h = self.cam_h * (box[3] - box[1]) / below
            s = self.samples.get(n)
            if s is None:
                s = self.samples[n] = deque(maxlen=MAX_HEIGHT_SAMPLES)
            s.append(float(np.clip(h, *HEIGHT_BOUNDS)))

    def half(self, n: int) -> float:
        s = self.samples.get(n)
        return 0.5 * (float(np.median(s)) if s else self.default)

    def half_std(self, n: int) -> float:
        """Standard deviation (m) of :meth:`half`: the spread of the track's height samples
        over their square-root count (floored), the population spread before three samples."""
        s = self.samples.get(n, [])
        if len(s) < 3:
            return 0.5 * HEIGHT_PRIOR_STD
        return 0.5 * max(HEIGHT_FLOOR_STD, float(np.std(s)) / np.sqrt(len(s)))
