"""Which inputs the estimator can use: the rule for physically meaningless boxes and files.

A ``sequence.npz`` can pass FORMAT.md's validation (shapes, dtypes, NaN pattern, no inverted
box) and still describe something no camera can see. The rule (FORMAT.md, "Unusable boxes"):

- **Boxes are dropped** — set to NaN before estimation (the track is unobserved at that frame)
  and counted (``dropped_boxes`` in the result, a count in the summary) — when

  - ``absurd``: a coordinate's magnitude exceeds :data:`MAX_ABS_PX` (1e6 px, a thousand images
    away: an overflow or uninitialised memory, not a detection);
  - ``outside``: the box lies wholly outside the image ``[0, width] x [0, height]`` (no pixel
    of it was seen; a box partly outside, a person cut by the border, is kept). Judged on the
    boxes as the camera drew them: where ``import-mot`` (or the live API) undistorted or
    levelled them (:func:`boxes_moved`), it applied this clause to the raw boxes first, and
    the moved ones are not held to ``[0, width] x [0, height]`` (the pinhole image of a lens,
    or the level image of a pitched camera, reaches beyond it);
  - ``horizon``: its ground point has no positive depth: the foot (bottom edge ``v_max``) is
    not at least :data:`FOOT_MARGIN_PX` below the horizon row ``cy`` (feet stand on the ground,
    below a horizontal camera; a foot 1 px from the horizon is ``fy * camera_height`` metres
    away), or — when the camera is above the half-height point (``camera_height >
    pedestrian_height / 2``, every usual mount) and the estimator reprojects the half-height
    point (``centre=True``; :meth:`hybrid_vb.estimator.Estimator.centre_rule`) — the box
    centre is not below ``cy`` (the centre is the half-height point's image, so it must lie
    below the horizon too). A person taller than twice the camera height has the centre
    above the horizon; an estimator reprojecting the feet keeps that box.

  The first rule that applies names the reason (absurd, then outside, then horizon).
- **The file is refused** in one line (:class:`~hybrid_vb.errors.FormatError`) when it had
  boxes and every one of them is unusable (a wrong ``cy``, a camera mounted tilted: nothing
  could be estimated), or when its camera is absurd (:func:`check_camera`).

A file without any box at all is not refused: its result has no positions.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import FormatError
from .sequence import Sequence

MAX_ABS_PX = 1e6  # px: a box coordinate beyond this is absurd
FOOT_MARGIN_PX = 1.0  # px: how far below the horizon row a foot must lie
MAX_IMAGE_PX = 100_000  # px: widest / tallest image accepted
MAX_FOCAL_PX = 1e6  # px: longest focal length accepted
MAX_CAMERA_HEIGHT = 100.0  # m
PEDESTRIAN_HEIGHT_RANGE = (0.3, 3.0)  # m: the assumed pedestrian height

REASONS = ("absurd", "outside", "horizon")
#: extras ``import-mot`` writes when it moved the boxes off the camera's own image
MOVED_KEYS = ("undistorted_model", "levelled_pitch_deg", "levelled_roll_deg",
              "levelled_attitude_deg")
_WORDS = {"absurd": "with absurd coordinates", "outside": "wholly outside the image",
          "horizon": "not below the horizon"}


@dataclass(frozen=True)
class Unusable:
    """Per-reason masks ``(T, N) bool`` of the boxes to drop (disjoint; see module doc)."""

    absurd: np.ndarray
    outside: np.ndarray
    horizon: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(T, N) bool: every box to drop."""
        return self.absurd | self.outside | self.horizon

    @property
    def count(self) -> int:
        return int(self.mask.sum())

    def counts(self) -> dict[str, int]:
        return {r: int(getattr(self, r).sum()) for r in REASONS}

    def describe(self) -> str:
        """``"3 unusable boxes dropped (2 not below the horizon, 1 wholly outside the
        image)"``."""
        parts = [f"{k} {_WORDS[r]}" for r, k in self.counts().items() if k]
        n = self.count
        if not n:
            return "no box dropped"
        return f"{n} unusable box{'es' if n != 1 else ''} dropped ({', '.join(parts)})"


def check_camera(seq: Sequence, where: str = "sequence") -> None:
    """Refuse (one-line :class:`FormatError` naming ``where`` and the key) a camera no image
    could come from: intrinsics not of FORMAT.md's pinhole form ``[[fx, 0, cx], [0, fy, cy],
    [0, 0, 1]]`` (as :func:`~hybrid_vb.sequence.validate_sequence_arrays` refuses in a file;
    here for a :class:`Sequence` built in memory and the live camera), image sides above
    :data:`MAX_IMAGE_PX`, focal lengths above :data:`MAX_FOCAL_PX`, a principal point beyond
    :data:`MAX_ABS_PX`, a camera higher than :data:`MAX_CAMERA_HEIGHT` or a pedestrian height
    outside :data:`PEDESTRIAN_HEIGHT_RANGE`."""
    K = seq.intrinsics
    size = np.asarray(seq.image_size)
    if K[0, 1] != 0 or K[1, 0] != 0 or not np.array_equal(K[2], [0.0, 0.0, 1.0]):
        raise FormatError(f"{where}: key 'intrinsics': expected [[fx, 0, cx], [0, fy, cy], "
                          f"[0, 0, 1]] (zero skew, last row 0 0 1), got {K.tolist()}")
    if (size > MAX_IMAGE_PX).any():
        raise FormatError(f"{where}: key 'image_size': {size.tolist()} px is absurd (at most "
                          f"{MAX_IMAGE_PX} px a side)")
    if max(K[0, 0], K[1, 1]) > MAX_FOCAL_PX:
        raise FormatError(f"{where}: key 'intrinsics': focal lengths fx={K[0, 0]:g}, "
                          f"fy={K[1, 1]:g} px are absurd (at most {MAX_FOCAL_PX:g} px)")
    if max(abs(K[0, 2]), abs(K[1, 2])) > MAX_ABS_PX:
        raise FormatError(f"{where}: key 'intrinsics': principal point cx={K[0, 2]:g}, "
                          f"cy={K[1, 2]:g} px is absurd (at most {MAX_ABS_PX:g} px)")
    if seq.camera_height > MAX_CAMERA_HEIGHT:
        raise FormatError(f"{where}: key 'camera_height': {seq.camera_height:g} m is absurd "
                          f"(at most {MAX_CAMERA_HEIGHT:g} m)")
    lo, hi = PEDESTRIAN_HEIGHT_RANGE
    if not lo <= seq.pedestrian_height <= hi:
        raise FormatError(f"{where}: key 'pedestrian_height': {seq.pedestrian_height:g} m is "
                          f"not a person's height (expected {lo:g} to {hi:g} m)")


def outside_image(boxes: np.ndarray, width: float, height: float) -> np.ndarray:
    """(...) bool: boxes ``(..., 4)`` px lying wholly outside the image ``[0, width] x [0,
    height]`` (the outside clause; False for NaN rows)."""
    b = np.asarray(boxes, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return ((b[..., 2] <= 0) | (b[..., 0] >= float(width)) | (b[..., 3] <= 0)
                | (b[..., 1] >= float(height)))


def boxes_moved(seq: Sequence) -> bool:
    """Whether ``import-mot`` undistorted or levelled the boxes of ``seq`` (its extras
    :data:`MOVED_KEYS`): they are then not in the camera's own image, and the outside clause
    was applied before they were moved."""
    return any(k in seq.extras for k in MOVED_KEYS)


def unusable_boxes(seq: Sequence, centre: bool = True) -> Unusable:
    """The boxes of ``seq`` the rule drops (module docstring), by reason."""
    return unusable_box_masks(seq.boxes, seq, centre, outside=not boxes_moved(seq))


def unusable_box_masks(boxes: np.ndarray, camera, centre: bool = True,
                       outside: bool = True) -> Unusable:
    """The rule on boxes ``(..., 4)`` (NaN rows: not observed) of a camera with
    ``image_size``, ``intrinsics``, ``camera_height`` and ``pedestrian_height`` (a sequence,
    or one frame's boxes of a live stream). ``centre=False`` leaves out the centre clause
    (for an estimator that reprojects the feet, not the half-height point); ``outside=False``
    the outside clause (boxes moved off the camera's own image, judged before they were)."""
    b = np.asarray(boxes, dtype=np.float64)
    obs = np.isfinite(b[..., 0])
    with np.errstate(invalid="ignore", over="ignore"):
        absurd = obs & (np.abs(b) > MAX_ABS_PX).any(-1)
        outside = obs & ~absurd & outside_image(b, *camera.image_size) & outside
        cy = float(camera.intrinsics[1, 2])
        bad_row = b[..., 3] <= cy + FOOT_MARGIN_PX
        if centre and camera.camera_height > 0.5 * camera.pedestrian_height:
            bad_row |= 0.5 * (b[..., 1] + b[..., 3]) <= cy
        horizon = obs & ~absurd & ~outside & bad_row
    return Unusable(absurd=absurd, outside=outside, horizon=horizon)


def drop_unusable_boxes(seq: Sequence, where: str = "sequence",
                        centre: bool = True) -> tuple[Sequence, Unusable]:
    """``seq`` with the unusable boxes set to NaN, and which they were.

    Checks the camera first (:func:`check_camera`); raises a one-line :class:`FormatError`
    naming ``where`` when the file had boxes and none of them is usable. Returns the input
    itself when nothing is dropped."""
    check_camera(seq, where)
    bad = unusable_boxes(seq, centre)
    n_obs = int(seq.observed.sum())
    if n_obs and bad.count == n_obs:
        c = bad.counts()
        hint = (f" — check cy = {seq.intrinsics[1, 2]:g} in 'intrinsics' and the camera's tilt "
                "(the optical axis must be horizontal)" if c["horizon"] else "")
        parts = ", ".join(f"{k} {_WORDS[r]}" for r, k in c.items() if k)
        raise FormatError(f"{where}: key 'boxes': none of the {n_obs} boxes is usable "
                          f"({parts}){hint}")
    if not bad.count:
        return seq, bad
    boxes = seq.boxes.copy()
    boxes[bad.mask] = np.nan
    return replace(seq, boxes=boxes), bad
