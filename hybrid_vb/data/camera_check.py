"""What the boxes themselves say about the camera: its horizon row (a pitch, or a wrong ``cy``)
and its height in pedestrian heights.

For a level camera (FORMAT.md) a standing person at depth ``Z`` has its feet at ``v_f = cy + fy
H / Z`` and a box ``h = fy h_i / Z`` tall, so ``(v_f - cy) / h = H / h_i``: the camera height
``H`` over the person's height, whatever the depth. With the wrong horizon row (a camera
pitched by ``p``: the horizon at ``cy - fy tan p``; or a wrong ``cy``) that ratio drifts with
depth, and with a roll it drifts across the image. :func:`check_camera` finds the pitch and
the roll whose levelled feet and heads (:func:`hybrid_vb.level.level_pixels`) make ``log((v_f
- cy) / h)`` least spread (a trimmed variance: the central 90 % of the boxes, so a sitting
person or a false detection does not decide; line searches in turn), and the ratio's median
there; their spread by a bootstrap over the tracks (a person's boxes share a height),
seeded. Boxes touching the image border are left out (their edges are not the person's), and
so are those whose feet are not below the stated horizon row ``cy`` (what ``smooth`` drops as
unusable, :data:`hybrid_vb.inputs.FOOT_MARGIN_PX`): the log ratio has no value there, and one
such box (a false detection) would otherwise decide the pitch, which the fit would then move
until that one foot lies below the horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..inputs import FOOT_MARGIN_PX
from ..level import MAX_PITCH_RAD, level_pixels

#: fewer usable boxes than this, or fewer tracks, and nothing is estimated
MIN_BOXES, MIN_TRACKS = 30, 3
_TRIM = 0.05  # each tail of the log ratios left out of the spread


@dataclass
class CameraCheck:
    """The estimate: ``pitch`` (rad, positive = looking down) and its bootstrap std
    ``pitch_std``; ``horizon_row`` (px) = where the level camera's horizon lies in the image
    (``cy - fy tan(pitch)``); ``ratio`` = camera height over the median pedestrian height, with
    ``ratio_std``; from ``n_boxes`` boxes of ``n_tracks`` tracks."""

    pitch: float
    pitch_std: float
    horizon_row: float
    ratio: float
    ratio_std: float
    n_boxes: int
    n_tracks: int
    roll: float = 0.0
    roll_std: float = 0.0


def _usable(boxes: np.ndarray, image_size, cy: float) -> np.ndarray:
    """Mask ``(T, N)`` of boxes wholly inside the image (1 px margin) whose feet lie below the
    horizon row ``cy`` (by :data:`~hybrid_vb.inputs.FOOT_MARGIN_PX`, as ``smooth``'s rule)."""
    W, H = float(image_size[0]), float(image_size[1])
    with np.errstate(invalid="ignore"):
        return (np.isfinite(boxes).all(-1) & (boxes[..., 0] > 1) & (boxes[..., 2] < W - 1)
                & (boxes[..., 1] > 1) & (boxes[..., 3] < H - 1)
                & (boxes[..., 3] > cy + FOOT_MARGIN_PX))


def _log_ratios(boxes: np.ndarray, K: np.ndarray, pitch: float, roll: float) -> np.ndarray:
    """``log((v_f - cy) / (v_f - v_h))`` of boxes ``(M, 4)`` levelled by ``pitch``, ``roll``:
    the feet and the head, the middles of the bottom and top edges, moved as points (exact
    for pitch alone, where a row maps to a row; first order in the roll)."""
    uc = 0.5 * (boxes[:, 0] + boxes[:, 2])
    feet = level_pixels(np.stack([uc, boxes[:, 3]], -1), K, pitch, roll)[:, 1]
    head = level_pixels(np.stack([uc, boxes[:, 1]], -1), K, pitch, roll)[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log((feet - K[1, 2]) / (feet - head))


def _spread(boxes, K, pitch, roll) -> float:
    r = _log_ratios(boxes, K, pitch, roll)
    if not np.isfinite(r).all():  # feet at or above the horizon: not this camera
        return math.inf
    lo, hi = np.quantile(r, [_TRIM, 1 - _TRIM])
    return float(np.var(r[(r >= lo) & (r <= hi)]))


def _line_min(f, grid: np.ndarray) -> float:
    """The minimum of ``f`` on the grid, refined by golden sections in its best cell."""
    vals = np.array([f(x) for x in grid])
    k = int(np.argmin(vals))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    while b - a > 1e-6:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return 0.5 * (a + b)


def _fit(boxes: np.ndarray, K: np.ndarray, around=None) -> tuple[float, float, float]:
    """``(pitch, roll, ratio)`` of boxes ``(M, 4)``: the pitch on a grid over
    +-MAX_PITCH_RAD, then the roll over +-20 deg and the pitch again, in turn (each a line
    search, :func:`_line_min`); from ``around = (pitch, roll)``, 3 deg either side of it."""
    near = np.radians(np.linspace(-3.0, 3.0, 13))
    if around is None:
        pitch = _line_min(lambda p: _spread(boxes, K, p, 0.0),
                          np.linspace(-MAX_PITCH_RAD, MAX_PITCH_RAD, 61))
        roll, rolls = 0.0, np.radians(np.linspace(-20.0, 20.0, 41))
    else:
        pitch, roll = around
        rolls = roll + near
    for _ in range(4):
        roll = _line_min(lambda r, p=pitch: _spread(boxes, K, p, r), rolls)
        pitch = _line_min(lambda p, r=roll: _spread(boxes, K, p, r), pitch + near)
        rolls = roll + near
    return pitch, roll, float(np.exp(np.median(_log_ratios(boxes, K, pitch, roll))))


def check_camera(seqs, bootstrap: int = 100, seed: int = 0,
                 progress=None) -> CameraCheck | None:
    """The camera as the boxes of ``seqs`` see it (module docstring), pooled: one
    :class:`~hybrid_vb.sequence.Sequence` or several of the same camera (intrinsics and image
    size; ``ValueError`` otherwise), their tracks bootstrapped together. None with fewer than
    :data:`MIN_BOXES` usable boxes or :data:`MIN_TRACKS` tracks. The boxes are taken as given:
    a file's are level, so a pitch found here is what its camera had beyond what it says.
    ``progress``: called with no argument after each bootstrap draw (a progress bar's)."""
    seqs = [seqs] if hasattr(seqs, "boxes") else list(seqs)
    K = np.asarray(seqs[0].intrinsics, np.float64)
    size = np.asarray(seqs[0].image_size)
    per_track = []
    for q in seqs:
        if not (np.allclose(q.intrinsics, K) and np.array_equal(np.asarray(q.image_size), size)):
            raise ValueError("the sequences have different cameras (intrinsics or image size); "
                             "check each camera on its own")
        mask = _usable(np.asarray(q.boxes, np.float64), size, K[1, 2])
        per_track += [q.boxes[mask[:, n], n] for n in np.flatnonzero(mask.any(0))]
    n_boxes = sum(len(b) for b in per_track)
    if n_boxes < MIN_BOXES or len(per_track) < MIN_TRACKS:
        return None
    pitch, roll, ratio = _fit(np.concatenate(per_track), K)
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(bootstrap):
        pick = rng.integers(0, len(per_track), len(per_track))
        draws.append(_fit(np.concatenate([per_track[i] for i in pick]), K,
                          around=(pitch, roll)))
        if progress is not None:
            progress()
    draws = np.array(draws) if draws else np.full((1, 3), np.nan)
    return CameraCheck(pitch=pitch, pitch_std=float(np.std(draws[:, 0])),
                       horizon_row=float(K[1, 2] - K[1, 1] * math.tan(pitch)), ratio=ratio,
                       ratio_std=float(np.std(draws[:, 2])), n_boxes=int(n_boxes),
                       n_tracks=len(per_track), roll=roll,
                       roll_std=float(np.std(draws[:, 1])))
