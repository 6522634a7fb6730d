"""The checks of what a caller hands :class:`~hybrid_vb.stream.OnlineEstimator`: track ids,
boxes, the camera's attitude, odometry readings and the camera itself, each refused with a
one-line :class:`StreamInputError` naming the argument (strings and bools are no numbers, though
numpy would convert them); the boxes the estimator cannot use
(:func:`_unusable`); a keyframe step's odometry composed from its frames' readings
(:func:`_compose`)."""

from __future__ import annotations

import numbers
import reprlib
from collections.abc import Mapping

import numpy as np

from .errors import HybridVBError
from .framerate import compose_odometry


class StreamInputError(HybridVBError, ValueError):
    """A refused argument of :class:`OnlineEstimator` (a ``ValueError``; one line naming the
    track id or the argument). A refused :meth:`OnlineEstimator.update` changes nothing."""


def _track_id(i) -> int:
    if isinstance(i, (bool, np.bool_)) or not isinstance(i, numbers.Integral):
        raise StreamInputError(f"track id {i!r}: ids must be integers")
    if not -(2**63) <= int(i) < 2**63:
        raise StreamInputError(f"track id {i}: ids must be signed 64-bit integers (-2**63 to "
                               "2**63 - 1)")
    return int(i)


def _reals(value) -> np.ndarray:
    """``value`` as float64, or a ``ValueError`` (``TypeError``) for strings, bools or complex
    numbers, which numpy would convert (``"1"`` to 1.0, True to 1.0, ``1j`` to 0.0), and for
    what is no array of numbers."""
    a = np.asarray(value)
    items = (a.ravel() if a.dtype.kind == "O" else value if isinstance(value, (list, tuple))
             else ())
    if a.dtype.kind in "bcUSVMm" or any(isinstance(v, (str, bytes, bool, np.bool_))
                                        for v in items):
        raise ValueError("not numbers")
    return np.asarray(a, dtype=np.float64)


def _parse_boxes(boxes) -> dict[int, np.ndarray]:
    """``boxes`` checked: id -> (4,) float64."""
    if not isinstance(boxes, Mapping):
        raise StreamInputError("boxes must map track id -> [u_min, v_min, u_max, v_max], got "
                               f"{type(boxes).__name__}")
    out = {}
    for key, box in boxes.items():
        i = _track_id(key)
        try:
            b = _reals(box)
        except (TypeError, ValueError):
            raise StreamInputError(f"track {i}: box {box!r} is not 4 numbers") from None
        if b.shape != (4,):
            raise StreamInputError(f"track {i}: box must be [u_min, v_min, u_max, v_max], got "
                                   f"shape {b.shape}")
        if not np.isfinite(b).all():
            raise StreamInputError(f"track {i}: box {b.tolist()} is not finite")
        if b[2] <= b[0] or b[3] <= b[1]:
            raise StreamInputError(f"track {i}: box {b.tolist()} has u_max <= u_min or "
                                   "v_max <= v_min")
        if i in out:
            raise StreamInputError(f"track {i}: given twice")
        out[i] = b
    return out


def _parse_attitude(attitude, names) -> tuple[float, float]:
    """``(pitch, roll)`` in radians, each checked (finite, within 30 deg)."""
    from .level import check_pitch

    try:
        pitch, roll = attitude
    except (TypeError, ValueError):
        raise StreamInputError(f"attitude must be (pitch, roll) in radians, got {attitude!r}"
                               ) from None
    for v, name in ((pitch, names[0]), (roll, names[1])):
        if isinstance(v, (str, bytes, bool, np.bool_)):  # float() would take "0.1", True
            raise StreamInputError(f"{name} must be a number of radians, got {v!r}")
    try:
        return check_pitch(pitch, names[0]), check_pitch(roll, names[1])
    except ValueError as exc:
        raise StreamInputError(str(exc)) from None


def _parse_odometry(odometry):
    """None or ``(reading (3,), sigma (3,))`` checked as FORMAT.md's odometry rows."""
    if odometry is None:
        return None
    try:
        reading, sigma = odometry
    except (TypeError, ValueError):
        raise StreamInputError("odometry must be (reading [dx, dy, dyaw], sigma [3]) or "
                               "None") from None
    arrays = []
    for name, v in (("reading", reading), ("sigma", sigma)):
        try:
            arrays.append(_reals(v))
        except (TypeError, ValueError):
            raise StreamInputError(f"odometry: {name} must be 3 numbers, got "
                                   f"{reprlib.repr(v)}") from None
    r, s = arrays
    if r.shape != (3,) or s.shape != (3,):
        raise StreamInputError(f"odometry: reading and sigma must have 3 values, got shapes "
                               f"{r.shape} and {s.shape}")
    if not np.isfinite(s).all() or (s <= 0).any():
        raise StreamInputError(f"odometry: sigma must be 3 finite numbers > 0, got "
                               f"{s.tolist()}")
    nan = np.isnan(r)
    if np.isinf(r).any() or not (nan.all() or not nan.any() or (nan[:2].all() and not nan[2])):
        raise StreamInputError(f"odometry: reading {r.tolist()} must be all finite, NaN in "
                               "dx, dy only (yaw alone), or all NaN (none)")
    return r, s


def _numbers(value, name: str, what: str) -> np.ndarray:
    """``value`` as float64 when it is a real number or an array of them (no strings, no
    bools), else a :class:`StreamInputError` naming ``name``, which must be ``what``."""
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):
        a = None
    if a is None or a.dtype.kind not in "fiu":
        raise StreamInputError(f"{name} must be {what}, got {value!r}")
    return a.astype(np.float64)


def _metres(value, name: str) -> float:
    """``value`` as one float (m), else a :class:`StreamInputError` naming ``name``."""
    a = _numbers(value, name, "a number of metres")
    if a.shape != ():
        raise StreamInputError(f"{name} must be one number of metres, got {value!r}")
    return float(a)


def _camera_args(intrinsics, image_size, camera_height, pedestrian_height):
    """Checked ``(intrinsics (3, 3), image_size (2,), camera_height, pedestrian_height)``."""
    from types import SimpleNamespace

    from .inputs import check_camera

    K = _numbers(intrinsics, "intrinsics", "a (3, 3) pinhole matrix of numbers (px)")
    size = _numbers(image_size, "image_size", "(width, height), whole numbers of pixels")
    h, ph = _metres(camera_height, "camera_height"), _metres(pedestrian_height,
                                                             "pedestrian_height")
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise StreamInputError("intrinsics must be a finite (3, 3) pinhole matrix with fx, fy "
                               "> 0")
    if size.shape != (2,) or not np.isfinite(size).all() or (size <= 0).any():
        raise StreamInputError(f"image_size must be (width, height) > 0, got {size.tolist()}")
    if (size != np.round(size)).any():
        raise StreamInputError(f"image_size must be whole numbers of pixels, got "
                               f"{size.tolist()}")
    if not (np.isfinite(h) and h > 0):
        raise StreamInputError(f"camera_height must be > 0 m, got {h}")
    cam = SimpleNamespace(intrinsics=K, image_size=size.astype(np.int64), camera_height=h,
                          pedestrian_height=ph)
    try:
        check_camera(cam, where="camera")
    except HybridVBError as exc:  # the file's wording ("camera: key 'x'") as an argument's
        raise StreamInputError(str(exc).replace("camera: key ", "argument ")) from None
    return K, cam.image_size, h, ph


def _unusable(boxes: dict[int, np.ndarray], camera, centre: bool = True,
              outside: bool = True) -> tuple:
    """Ids whose boxes the FORMAT.md rule drops (sorted; ``centre``: with its centre
    clause; ``outside``: with its outside clause, off for boxes already moved off the
    camera's own image, which :func:`_outside` judged before)."""
    from .inputs import unusable_box_masks

    if not boxes:
        return ()
    ids = list(boxes)
    stacked = np.stack([boxes[i] for i in ids])
    mask = unusable_box_masks(stacked, camera, centre, outside).mask
    mask |= ~np.isfinite(stacked).all(-1)  # no level camera could see it (hybrid_vb.level)
    return tuple(sorted(i for i, bad in zip(ids, mask) if bad))


def _outside(boxes: dict[int, np.ndarray], camera) -> set:
    """Ids whose boxes, as the camera drew them, lie wholly outside its image (FORMAT.md's
    outside clause, judged before undistorting or levelling)."""
    from .inputs import outside_image

    return {i for i, b in boxes.items() if outside_image(b, *camera.image_size)}


def _level_pinhole(boxes: dict[int, np.ndarray], camera, pitch: float, roll: float,
                   distortion, centre: bool,
                   file_moved: bool = False) -> tuple[dict, tuple, set | None]:
    """One frame's boxes on the level pinhole camera FORMAT.md needs (undistorted with
    ``distortion``, a :class:`~hybrid_vb.undistort.Lens` or None, then levelled by ``pitch`` /
    ``roll``, rad), the ids the unusable-box rule drops, sorted (the outside clause on the
    boxes as the camera drew them, the others on the moved ones; ``file_moved``: a file's
    boxes import-mot moved already, whose outside clause it judged), and, where this call
    moved them, the ids whose box the image's bottom border cut, judged before (else None:
    the estimator judges each box against the image height)."""
    moved = bool(boxes) and bool(pitch or roll or distortion is not None)
    outside = _outside(boxes, camera) if moved else set()
    cut = None
    if moved:
        from .level import level_boxes
        from .smoother import clipped_bottom
        from .undistort import undistort_boxes

        cut = {i for i, b in boxes.items() if clipped_bottom(b, camera.image_size[1])}

        ids = list(boxes)
        pinhole = np.stack([boxes[i] for i in ids])
        if distortion is not None:
            pinhole = undistort_boxes(pinhole, camera.intrinsics, distortion)
        boxes = dict(zip(ids, level_boxes(pinhole, camera.intrinsics, pitch, roll)))
    rest = _unusable(boxes, camera, centre, outside=not (moved or file_moved))
    return boxes, tuple(sorted(outside | set(rest))), cut


def _timestamp(timestamp, last: float | None) -> float:
    """``timestamp`` as seconds after ``last`` (the previous frame's; None at the first), or
    a :class:`StreamInputError` naming it."""
    real = isinstance(timestamp, numbers.Real) or (
        isinstance(timestamp, np.ndarray) and timestamp.shape == () and
        timestamp.dtype.kind in "fiu")
    if not real or isinstance(timestamp, (bool, np.bool_)):
        raise StreamInputError(f"timestamp must be a number of seconds, got "
                               f"{timestamp!r}")
    try:
        stamp = float(timestamp)
    except OverflowError:  # a Python int past 1e308
        raise StreamInputError("timestamp must be finite, got an integer past 1e308") from None
    if not np.isfinite(stamp):
        raise StreamInputError(f"timestamp must be finite, got {stamp}")
    if last is not None and stamp <= last:
        raise StreamInputError(f"timestamp {stamp:g} s is not after the previous frame's "
                               f"{last:g} s (timestamps must increase)")
    return stamp


def _warn_uncalibrated(estimator) -> None:
    """The warning ``smooth`` gives for a checkpoint without a smoother calibration."""
    if not estimator.calibrated:
        import warnings

        warnings.warn(estimator.uncalibrated_note, UserWarning, stacklevel=3)


def _compose(readings: list):
    """The odometry of one keyframe step from the readings of its frames (None: none given):
    one reading as it is, several composed (:func:`~hybrid_vb.framerate.compose_odometry`);
    sigma ``s * sqrt(k)`` for one constant ``s`` over ``k`` frames, else the root sum of
    squares."""
    given = [r for r in readings if r is not None]
    if not given:
        return None
    k = len(readings)
    rows = np.array([np.full(3, np.nan) if r is None else r[0] for r in readings])
    reading = rows[0] if k == 1 else compose_odometry(rows, np.array([0, k]))[0]
    sigmas = [s for _, s in given]
    if len(given) == k and all(np.array_equal(s, sigmas[0]) for s in sigmas):
        sigma = sigmas[0] * np.sqrt(np.float64(k))
    else:
        sigma = np.sqrt(np.sum(np.square(sigmas), axis=0))
    return reading, sigma
