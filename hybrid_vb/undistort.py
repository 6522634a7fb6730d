"""Boxes from a camera with lens distortion, moved to the pinhole camera FORMAT.md needs.

Two models (:class:`Lens`). OpenCV's default (Kalibr's ``radtan``, ROS's ``plumb_bob``): five
coefficients ``[k1, k2, p1, p2, k3]`` acting on normalised coordinates ``x = (u - cx) / fx``,
``y = (v - cy) / fy`` of the ideal pinhole image, ``r^2 = x^2 + y^2``::

    x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y

and OpenCV's fisheye model (Kalibr's ``equidistant``, :func:`fisheye`), both with the same
``K`` before and after (a detector on the raw frames; the estimator then runs on the
undistorted pinhole camera of the same ``K``). A pixel is undistorted exactly (to 1e-9,
Newton's method on the two equations, vectorised). A box is not a point: a standing person's
outline, straight in the pinhole image, curves in the distorted one, and the box a detector
draws bounds that curve: :func:`distort_boxes` is that bounding box, and
:func:`undistort_boxes` solves for the pinhole box whose distorted outline it is.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .box_solve import invert_boxes

#: the coefficients' names, in OpenCV's order
COEFFICIENTS = ("k1", "k2", "p1", "p2", "k3")


@dataclass(frozen=True)
class Lens:
    """A lens model: ``model`` ``"radtan"`` (OpenCV's ``cv2.undistort`` model, ``coeffs``
    ``[k1, k2, p1, p2, k3]``) or ``"fisheye"`` (OpenCV's ``cv2.fisheye``, Kannala-Brandt's
    equidistant model, ``coeffs`` ``[k1, k2, k3, k4]``: ``theta = atan(r)``, ``theta_d =
    theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``, ``x_d = x theta_d / r``)."""

    model: str
    coeffs: tuple

    def distort_normalised(self, xy: np.ndarray) -> np.ndarray:
        """Normalised pinhole coordinates ``[..., 2]`` as the lens records them."""
        if self.model == "radtan":
            return _distort_radtan(xy, np.asarray(self.coeffs))
        k1, k2, k3, k4 = self.coeffs
        r = np.hypot(xy[..., 0], xy[..., 1])
        th = np.arctan(r)
        t2 = th * th
        thd = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(r > 1e-12, thd / r, 1.0)
        return xy * scale[..., None]


def fisheye(coeffs, what: str = "fisheye") -> Lens:
    """A fisheye :class:`Lens` from ``[k1, k2, k3, k4]``; ``ValueError`` naming ``what`` unless
    4 finite numbers."""
    try:
        k = np.asarray(coeffs, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be 4 numbers k1 k2 k3 k4, got {coeffs!r}") from None
    if k.size != 4 or not np.isfinite(k).all():
        raise ValueError(f"{what} must be 4 finite numbers k1 k2 k3 k4, got {k.tolist()}")
    return Lens("fisheye", tuple(float(v) for v in k))


def check_distortion(coeffs, what: str = "distortion") -> Lens:
    """``coeffs`` as a :class:`Lens`: a Lens as it is, else OpenCV's radtan model from 4 or 5
    numbers ``[k1, k2, p1, p2, k3]`` (4 padded with a zero ``k3``, as OpenCV reads them);
    ``ValueError`` naming ``what`` unless 4 or 5 finite numbers."""
    if isinstance(coeffs, Lens):
        return coeffs
    try:
        d = np.asarray(coeffs, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be 4 or 5 numbers k1 k2 p1 p2 [k3], got {coeffs!r}"
                         ) from None
    if d.size not in (4, 5) or not np.isfinite(d).all():
        raise ValueError(f"{what} must be 4 or 5 finite numbers k1 k2 p1 p2 [k3], got "
                         f"{d.tolist()}")
    return Lens("radtan", tuple(float(v) for v in np.concatenate([d, np.zeros(5 - d.size)])))


def _distort_radtan(xy: np.ndarray, d: np.ndarray) -> np.ndarray:
    k1, k2, p1, p2, k3 = d
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return np.stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                     y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y], -1)


def distort_pixels(uv: np.ndarray, intrinsics: np.ndarray, coeffs) -> np.ndarray:
    """Pinhole pixels ``[..., 2]`` as the distorted camera records them (the model above)."""
    K = np.asarray(intrinsics, np.float64)
    d = check_distortion(coeffs)
    uv = np.asarray(uv, np.float64)
    f, c = np.array([K[0, 0], K[1, 1]]), K[:2, 2]
    return d.distort_normalised((uv - c) / f) * f + c


def undistort_pixels(uv: np.ndarray, intrinsics: np.ndarray, coeffs) -> np.ndarray:
    """The inverse of :func:`distort_pixels`: recorded pixels ``[..., 2]`` where the pinhole
    camera of the same ``K`` sees them; Newton's method (a central-difference Jacobian) from
    the recorded point, to 1e-9 px; NaN where it does not converge or lands beyond the lens's
    valid field (:func:`max_valid_radius`, where the model folds back and a pixel has two
    pinhole points)."""
    K = np.asarray(intrinsics, np.float64)
    d = check_distortion(coeffs)
    uv = np.asarray(uv, np.float64)
    f, c = np.array([K[0, 0], K[1, 1]]), K[:2, 2]
    target = (uv - c) / f
    xy = target.copy()
    h = 1e-7
    with np.errstate(all="ignore"):
        for _ in range(50):
            r = d.distort_normalised(xy) - target
            if not (np.abs(r) * f > 1e-10).any():
                break
            J = np.empty(xy.shape + (2,))
            for k in range(2):
                e = np.zeros(2)
                e[k] = h
                J[..., k] = (d.distort_normalised(xy + e)
                             - d.distort_normalised(xy - e)) / (2 * h)
            det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
            dx = (J[..., 1, 1] * r[..., 0] - J[..., 0, 1] * r[..., 1]) / det
            dy = (J[..., 0, 0] * r[..., 1] - J[..., 1, 0] * r[..., 0]) / det
            xy = xy - np.stack([dx, dy], -1)
        bad = ~(np.abs(d.distort_normalised(xy) - target) * f <= 1e-6).all(-1)
        bad |= ~(np.hypot(xy[..., 0], xy[..., 1]) < max_valid_radius(d))  # a folded root
    out = xy * f + c
    out[bad] = np.nan
    return out


_SAMPLES = np.linspace(0.0, 1.0, 17)  # points per side of a box's outline


def distort_boxes(boxes: np.ndarray, intrinsics: np.ndarray, coeffs) -> np.ndarray:
    """Pinhole boxes ``[..., 4]`` (px) as the distorted camera's detector would draw them:
    the bounding box of the distorted outline (each side sampled at 17 points: the extremes of
    a smooth curve, to below 0.01 px at any real lens). The forward model that
    :func:`undistort_boxes` inverts, and a simulator."""
    boxes = np.asarray(boxes, np.float64)
    u0, v0, u1, v1 = (boxes[..., k, None] for k in range(4))
    s = _SAMPLES
    us, vs = u0 + s * (u1 - u0), v0 + s * (v1 - v0)
    ones = np.ones_like(s)
    outline = np.concatenate([np.stack([us, v0 * ones], -1), np.stack([us, v1 * ones], -1),
                              np.stack([u0 * ones, vs], -1), np.stack([u1 * ones, vs], -1)],
                             axis=-2)
    d = distort_pixels(outline, intrinsics, coeffs)
    return np.concatenate([d.min(-2), d.max(-2)], -1)


def undistort_boxes(boxes: np.ndarray, intrinsics: np.ndarray, coeffs) -> np.ndarray:
    """Boxes ``[..., 4]`` (px) of the distorted camera as the pinhole camera of the same ``K``
    would draw them: the pinhole box whose distorted outline the given box bounds
    (:func:`distort_boxes`), by Newton's method (a forward-difference Jacobian, vectorised),
    from the box through its sides' points nearest the image centre undistorted. Exact for a
    box that bounds a person's straight outline (to 1e-6 px); NaN for NaN boxes and where it
    does not converge (beyond the lens's valid field)."""
    boxes = np.asarray(boxes, np.float64)
    K = np.asarray(intrinsics, np.float64)
    d = check_distortion(coeffs)
    cx, cy = K[0, 2], K[1, 2]
    shape = boxes.shape
    b = boxes.reshape(-1, 4)
    u0, v0, u1, v1 = (b[:, k] for k in range(4))
    with np.errstate(invalid="ignore"):
        row, col = np.clip(cy, v0, v1), np.clip(cx, u0, u1)
    pts = np.stack([np.stack(p, -1) for p in ((u0, row), (col, v0), (u1, row), (col, v1))], -2)
    und = undistort_pixels(pts, K, d)
    start = np.stack([und[:, 0, 0], und[:, 1, 1], und[:, 2, 0], und[:, 3, 1]], -1)
    q, solved = invert_boxes(lambda x: distort_boxes(x, K, d), b, start)
    q[~solved] = np.nan
    return q.reshape(shape)


def max_valid_radius(coeffs, limit: float = 3.0) -> float:
    """The normalised pinhole radius up to which the recorded radius still grows along the
    image's x axis (past it the model folds back: two radii record the same pixel), searched
    up to ``limit`` (72 deg off the axis); inf where it grows all the way."""
    return _max_valid_radius(check_distortion(coeffs), float(limit))


@functools.lru_cache(maxsize=64)
def _max_valid_radius(d: Lens, limit: float) -> float:
    r = np.linspace(0.0, limit, 30001)
    rd = np.hypot(*d.distort_normalised(np.stack([r, np.zeros_like(r)], -1)).T)
    falling = np.flatnonzero(np.diff(rd) <= 0)
    return float(r[falling[0]]) if falling.size else math.inf
