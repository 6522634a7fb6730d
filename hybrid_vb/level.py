"""Boxes of a camera pitched (and rolled), moved to the level camera that FORMAT.md requires.

FORMAT.md's camera has a horizontal optical axis: depth comes from how far below the horizon
row ``cy`` a pedestrian's feet are, so a camera pitched by a few degrees puts every depth
wrong (at ``fy = 370`` px, 3 deg moves the horizon by 19 px). A camera that only *rotates* can
be undone exactly for any pixel: the virtual level camera at the same place, with the same
intrinsics, sees pixel ``p_level ~ K R K^-1 p_pitched`` (a homography, whatever the depth).

Frames: the optical frame of FORMAT.md (X right, Y down, Z forward). ``pitch`` is the angle
of the real camera's optical axis below the horizontal, radians: positive = looking down (a
robot's camera aimed at the floor ahead), negative = looking up. ``roll`` is its rotation
about that axis, radians: positive = the image's right side lower (the camera's x axis below
the horizontal; the scene's horizon then rises to the right of the image).

A box is not a point: a vertical segment (FORMAT.md's pedestrian) seen pitched leans towards
the vertical vanishing point, and its box is a trapezium's bounding box, wider than the level
box and not centred on the feet (by tens of pixels at the image's side and 10 deg).
:func:`level_boxes` undoes that exactly for the segment model (tests/test_level.py): in closed
form for pitch alone, by Newton's method on the level box with roll (the pitched box is the
bounding box of the level box's four corners seen through the rotation, whatever it is).
"""

from __future__ import annotations

import math

import numpy as np

#: the largest |pitch| accepted: beyond it a level virtual camera of the same intrinsics no
#: longer sees most of what the real one sees
MAX_PITCH_RAD = math.radians(30.0)


def check_pitch(pitch: float, what: str = "pitch") -> float:
    """``pitch`` (or a roll; rad) as a float; ``ValueError`` naming ``what`` unless finite and
    within :data:`MAX_PITCH_RAD`."""
    try:
        p = float(pitch)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number of radians, got {pitch!r}") from None
    if not math.isfinite(p) or abs(p) > MAX_PITCH_RAD:
        raise ValueError(f"{what} must be finite and within +-{math.degrees(MAX_PITCH_RAD):g} "
                         f"deg, got {math.degrees(p) if math.isfinite(p) else p:g} deg")
    return p


def level_rotation(pitch: float, roll: float = 0.0) -> np.ndarray:
    """``R (3, 3)``: the real camera's axes (columns) in the level camera's optical frame, so
    that a ray ``r`` of the real camera is ``R @ r`` in the level one: pitched by ``pitch``
    (rad, positive = the optical axis below the horizontal; column 3 = ``[0, sin p, cos p]``),
    then rolled by ``roll`` about that axis (positive = its x axis below the horizontal)."""
    s, c = math.sin(pitch), math.cos(pitch)
    pitched = np.array([[1.0, 0.0, 0.0],
                        [0.0, c, s],
                        [0.0, -s, c]])
    if roll == 0.0:
        return pitched
    sr, cr = math.sin(roll), math.cos(roll)
    return pitched @ np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])


def _homography(K: np.ndarray, R: np.ndarray) -> np.ndarray:
    return K @ R @ np.linalg.inv(K)


def _apply(H: np.ndarray, uv: np.ndarray) -> np.ndarray:
    h = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], axis=-1) @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        out = h[..., :2] / h[..., 2:3]
    out[~(h[..., 2] > 1e-9)] = np.nan
    return out


def level_pixels(uv: np.ndarray, intrinsics: np.ndarray, pitch: float,
                 roll: float = 0.0) -> np.ndarray:
    """Pixels ``[..., 2]`` of the real (pitched, rolled) camera as the level camera (same
    intrinsics ``K``, same centre) sees them: ``K R K^-1 [u, v, 1]``, exact for any point; NaN
    where the ray points behind the level camera (never within 30 deg and the image)."""
    uv = np.asarray(uv, dtype=np.float64)
    K = np.asarray(intrinsics, dtype=np.float64)
    return _apply(_homography(K, level_rotation(pitch, roll)), uv)


def row_magnification(v: np.ndarray, intrinsics: np.ndarray, pitch: float) -> np.ndarray:
    """``r(v) = Z_level / Z_pitched`` of the points on pixel row ``v`` of the pitched camera
    (depth along the level camera's axis over that along the pitched one's): a horizontal
    offset ``du`` of that row is ``du / r(v)`` in the level image. ``cos p - sin p (v - cy) /
    fy``: one value per row, since for pure pitch a row maps to a row."""
    K = np.asarray(intrinsics, dtype=np.float64)
    return math.cos(pitch) - math.sin(pitch) * (np.asarray(v, np.float64) - K[1, 2]) / K[1, 1]


def _level_rows(v: np.ndarray, K: np.ndarray, pitch: float) -> np.ndarray:
    """Pixel rows ``v`` of a camera pitched by ``pitch`` as rows of the level one (for pure
    pitch a row maps to a row: any column gives it)."""
    return level_pixels(np.stack([np.full_like(v, K[0, 2]), v], -1), K, pitch)[..., 1]


def _corner_bbox(boxes: np.ndarray, H: np.ndarray) -> np.ndarray:
    """The bounding box ``[..., 4]`` of the four corners of ``boxes [..., 4]`` mapped by the
    homography ``H``."""
    u0, v0, u1, v1 = (boxes[..., k] for k in range(4))
    corners = np.stack([np.stack(c, -1) for c in ((u0, v0), (u1, v0), (u0, v1), (u1, v1))], -2)
    m = _apply(H, corners)
    return np.concatenate([m.min(-2), m.max(-2)], axis=-1)


def _level_boxes_rolled(boxes: np.ndarray, K: np.ndarray, pitch: float,
                        roll: float) -> np.ndarray:
    """:func:`level_boxes` with roll: the level box whose corners, seen through the rotation,
    have ``boxes`` as their bounding box, by Newton's method (a forward-difference Jacobian,
    vectorised over the boxes), from the bounding box of the given box's corners levelled. A
    box no level box gives (narrower than a rolled person can look, or absurd) keeps that
    start."""
    from .box_solve import invert_boxes

    R = level_rotation(pitch, roll)
    back = _homography(K, R.T)  # level pixels -> the real camera's
    shape = boxes.shape
    b = boxes.reshape(-1, 4)
    start = _corner_bbox(b, _homography(K, R))
    q, solved = invert_boxes(lambda x: _corner_bbox(x, back), b, start)
    q[~solved] = start[~solved]
    q[~np.isfinite(b).all(-1)] = np.nan
    return q.reshape(shape)


def level_boxes(boxes: np.ndarray, intrinsics: np.ndarray, pitch: float,
                roll: float = 0.0) -> np.ndarray:
    """Boxes ``[..., 4] = [u_min, v_min, u_max, v_max]`` (pixels) of a camera pitched by
    ``pitch`` (rad, positive = looking down), as the level camera of the same intrinsics
    would see them. NaN boxes stay NaN; ``pitch == 0`` returns a copy.

    FORMAT.md's pedestrian, a vertical segment facing the camera, seen level is the box
    ``[cx + a - b, v_h, cx + a + b, v_f]`` (``a``: its centre column's offset, ``b``: its half
    width); seen pitched, its left and right edges on row ``v`` are at ``cx + (a -+ b) r(v)``
    (:func:`row_magnification`), a trapezium leaning towards the vertical vanishing point, and
    the pitched box is that trapezium's bounding box. Its ``u_min`` is the left edge at the row
    where ``(a - b) r`` is least (the smaller ``r`` of the top and bottom rows when ``u_min >=
    cx``, else the larger), ``u_max`` likewise, which gives ``a - b`` and ``a + b`` exactly;
    the rows ``v_h``, ``v_f`` are the top and bottom rows levelled (:func:`level_pixels`).
    Exact for that model; for a detector's box of a person, as exact as the box. With
    ``roll`` (rad, positive = the image's right side lower) there is no such closed form: the
    level box is solved for by Newton's method (:func:`_level_boxes_rolled`, to 1e-9 px)."""
    boxes = np.asarray(boxes, dtype=np.float64)
    K = np.asarray(intrinsics, dtype=np.float64)
    if roll != 0.0:
        return _level_boxes_rolled(boxes, K, pitch, roll)
    if pitch == 0.0:
        return boxes.copy()
    cx = K[0, 2]
    r_top = row_magnification(boxes[..., 1], K, pitch)
    r_bot = row_magnification(boxes[..., 3], K, pitch)
    lo, hi = np.minimum(r_top, r_bot), np.maximum(r_top, r_bot)
    left, right = boxes[..., 0] - cx, boxes[..., 2] - cx
    a_minus_b = left / np.where(left >= 0, lo, hi)
    a_plus_b = right / np.where(right >= 0, hi, lo)
    # a box too narrow for its lean (a detector's, far off centre): its middle, scaled
    narrow = ~(a_plus_b > a_minus_b)
    mid, half = 0.5 * (left + right) / r_bot, 0.5 * (right - left) / r_bot
    a_minus_b = np.where(narrow, mid - half, a_minus_b)
    a_plus_b = np.where(narrow, mid + half, a_plus_b)
    top, bottom = _level_rows(boxes[..., 1], K, pitch), _level_rows(boxes[..., 3], K, pitch)
    return np.stack([cx + a_minus_b, top, cx + a_plus_b, bottom], axis=-1)


def pitch_boxes(boxes: np.ndarray, intrinsics: np.ndarray, pitch: float,
                roll: float = 0.0) -> np.ndarray:
    """The inverse of :func:`level_boxes`: the boxes ``[..., 4]`` (px) that a camera pitched by
    ``pitch`` (rad, positive = looking down) sees of the standing people whose level boxes are
    ``boxes`` (each the trapezium's bounding box: its rows through ``K R^T K^-1``, its edges
    ``cx + (a -+ b) r(v)`` on the top and bottom rows). To simulate a pitched camera, or what
    a wrong ``--pitch`` does. With ``roll``: the bounding box of the level box's corners seen
    through the rotation (the same thing, for any rotation)."""
    boxes = np.asarray(boxes, dtype=np.float64)
    K = np.asarray(intrinsics, dtype=np.float64)
    if roll != 0.0:
        return _corner_bbox(boxes, _homography(K, level_rotation(pitch, roll).T))
    if pitch == 0.0:
        return boxes.copy()
    cx = K[0, 2]
    rows = [_level_rows(boxes[..., k], K, -pitch) for k in (1, 3)]
    edges = []
    for v in rows:
        r = row_magnification(v, K, pitch)
        edges.append(((boxes[..., 0] - cx) * r, (boxes[..., 2] - cx) * r))
    left = np.minimum(edges[0][0], edges[1][0])
    right = np.maximum(edges[0][1], edges[1][1])
    return np.stack([cx + left, rows[0], cx + right, rows[1]], axis=-1)
