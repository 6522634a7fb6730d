"""``sequence.npz`` (input) and ``result.npz`` (output), exactly as FORMAT.md specifies.

:func:`load_sequence` / :func:`save_sequence` and :func:`load_result` / :func:`save_result`
validate every key; a violation raises :class:`~hybrid_vb.errors.FormatError` with one line that
names the file, the key and, where it applies, the frame and track. Files are read with
``allow_pickle=False`` and written atomically and deterministically (:mod:`hybrid_vb.npzio`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .npz_checks import _Checker, _fmt_shape
from .npzio import read_npz, write_npz

SEQUENCE_FORMAT = "hybrid_vb.sequence/1"
RESULT_FORMAT = "hybrid_vb.result/1"
PROTOCOLS = ("rollout", "one-step")

_SEQ_REQUIRED = ("format", "dt", "intrinsics", "image_size", "camera_height",
                 "pedestrian_height", "track_ids", "boxes")
_SEQ_OPTIONAL = ("gt_camera", "gt_positions", "frame_ids", "scene", "observer_id", "odometry",
                 "odometry_sigma")


@dataclass
class Sequence:
    """One ego-view sequence: T frames, N tracks (FORMAT.md ``sequence.npz``).

    Attributes
    ----------
    dt : float
        Seconds between frames.
    intrinsics : ndarray (3, 3)
        Pinhole matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
    image_size : ndarray (2,) int
        ``[width, height]``, pixels.
    camera_height, pedestrian_height : float
        Optical-centre height and assumed pedestrian height, metres.
    track_ids : ndarray (N,) int
    boxes : ndarray (T, N, 4)
        ``[u_min, v_min, u_max, v_max]`` pixels; all NaN where track n is unobserved at t.
    gt_camera : ndarray (T, 3) or None
        True camera poses ``[x, y, yaw]``, world frame.
    gt_positions : ndarray (T, N, 2) or None
        True world xy of each track, NaN where absent from the scene — also where a box is
        observed but no person stands there (a tracker's false track); such entries are left
        out of the metrics (:mod:`hybrid_vb.metrics`).
    frame_ids : ndarray (T,) int or None
    scene : str or None
    observer_id : int, str or None
    extras : dict
        Every other key of the file, kept verbatim (render parameters, true heights, ...).
    odometry : ndarray (T - 1, 3) or None
        Measured motion of camera t in the frame of camera t - 1, ``[dx, dy, dyaw]`` (m, m,
        rad); a NaN row = no reading, NaN in ``dx, dy`` only = rotation only (a gyroscope).
    odometry_sigma : ndarray (3,) or None
        Per-step standard deviation of those readings as the user states it (> 0).
    """

    dt: float
    intrinsics: np.ndarray
    image_size: np.ndarray
    camera_height: float
    pedestrian_height: float
    track_ids: np.ndarray
    boxes: np.ndarray
    gt_camera: np.ndarray | None = None
    gt_positions: np.ndarray | None = None
    frame_ids: np.ndarray | None = None
    scene: str | None = None
    observer_id: int | str | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    odometry: np.ndarray | None = None
    odometry_sigma: np.ndarray | None = None

    @property
    def T(self) -> int:  # noqa: N802 - the paper's symbol
        return int(self.boxes.shape[0])

    @property
    def N(self) -> int:  # noqa: N802
        return int(self.boxes.shape[1])

    @property
    def observed(self) -> np.ndarray:
        """(T, N) bool: a box was observed for track n at frame t."""
        return np.isfinite(self.boxes[..., 0])

    @property
    def has_ground_truth(self) -> bool:
        return self.gt_camera is not None and self.gt_positions is not None

    def without_ground_truth(self) -> Sequence:
        """A copy with every ``gt_*`` field (and ``gt_*`` extra) removed."""
        extras = {k: v for k, v in self.extras.items() if not k.startswith("gt_")}
        return replace(self, gt_camera=None, gt_positions=None, extras=extras)

    def first_frames(self, T: int) -> Sequence:
        """A copy of the first ``T`` frames (``2 <= T``; at most all of them): the per-frame
        fields cut (boxes, ground truth, frame ids, the ``T - 1`` odometry rows, the
        ``bottom_cut`` extra); the other extras as they are (a file's render parameters and
        true heights are not per frame)."""
        if int(T) != T or T < 2:
            raise ValueError(f"first_frames: T must be an integer >= 2, got {T!r}")
        T = min(int(T), self.T)

        def cut(a, n):
            return None if a is None else np.array(a[:n])

        extras = dict(self.extras)
        if "bottom_cut" in extras:
            extras["bottom_cut"] = cut(extras["bottom_cut"], T)
        return replace(self, boxes=np.array(self.boxes[:T]), gt_camera=cut(self.gt_camera, T),
                       gt_positions=cut(self.gt_positions, T),
                       frame_ids=cut(self.frame_ids, T), odometry=cut(self.odometry, T - 1),
                       extras=extras)

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {
            "format": np.array(SEQUENCE_FORMAT),
            "dt": np.array(float(self.dt)),
            "intrinsics": np.asarray(self.intrinsics, dtype=np.float64),
            "image_size": np.asarray(self.image_size, dtype=np.int64),
            "camera_height": np.array(float(self.camera_height)),
            "pedestrian_height": np.array(float(self.pedestrian_height)),
            "track_ids": np.asarray(self.track_ids, dtype=np.int64),
            "boxes": np.asarray(self.boxes, dtype=np.float64),
        }
        if self.gt_camera is not None:
            out["gt_camera"] = np.asarray(self.gt_camera, dtype=np.float64)
        if self.gt_positions is not None:
            out["gt_positions"] = np.asarray(self.gt_positions, dtype=np.float64)
        if self.frame_ids is not None:
            out["frame_ids"] = np.asarray(self.frame_ids, dtype=np.int64)
        if self.scene is not None:
            out["scene"] = np.array(str(self.scene))
        if self.observer_id is not None:
            oid = self.observer_id
            out["observer_id"] = np.array(oid if isinstance(oid, str) else int(oid))
        if self.odometry is not None:
            out["odometry"] = np.asarray(self.odometry, dtype=np.float64)
        if self.odometry_sigma is not None:
            out["odometry_sigma"] = np.asarray(self.odometry_sigma, dtype=np.float64)
        for k, v in self.extras.items():
            out.setdefault(k, np.asarray(v))
        return out


def _check_nan_pattern(c: _Checker, key: str, v: np.ndarray, track_ids: np.ndarray):
    """Each (t, n) entry is all-NaN or all-finite; no inf anywhere."""
    isnan = np.isnan(v)
    partial = isnan.any(-1) & ~isnan.all(-1)
    inf = np.isinf(v).any(-1)
    for mask, what in ((inf, "an infinite value"), (partial, "NaN in some but not all entries")):
        if mask.any():
            t, n = np.argwhere(mask)[0]
            c.fail(key, f"frame {t}, track {n} (id {track_ids[n]}): {what} {v[t, n].tolist()}")


def validate_sequence_arrays(arrays: dict[str, np.ndarray], where: str = "sequence") -> Sequence:
    """Check raw arrays against FORMAT.md and build a :class:`Sequence`.

    Raises :class:`FormatError` (one line naming ``where``, the key, frame and track).
    """
    c = _Checker(where, arrays)
    c.other_format(RESULT_FORMAT, "a result file (what smooth writes), not a sequence: give "
                   "the sequence.npz it was made from")
    c.require(_SEQ_REQUIRED)
    fmt = c.string("format")
    if fmt != SEQUENCE_FORMAT:
        c.fail("format", f"expected '{SEQUENCE_FORMAT}', got '{fmt}'")
    dt = c.finite_scalar("dt")
    K = c.real("intrinsics", (3, 3))
    c.all_finite("intrinsics", K, ("row", "column"))
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        c.fail("intrinsics", f"focal lengths must be > 0, got fx={K[0, 0]}, fy={K[1, 1]}")
    if K[0, 1] != 0 or K[1, 0] != 0 or not np.array_equal(K[2], [0.0, 0.0, 1.0]):
        c.fail("intrinsics", "expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] "
                             f"(zero skew, last row 0 0 1), got {K.tolist()}")
    size = c.integer("image_size", (2,))
    if (size <= 0).any():
        c.fail("image_size", f"width and height must be > 0, got {size.tolist()}")
    cam_h = c.finite_scalar("camera_height")
    ped_h = c.finite_scalar("pedestrian_height")
    ids = c.integer("track_ids")
    if ids.ndim != 1:
        c.fail("track_ids", f"expected shape (N,), got {_fmt_shape(ids.shape)}")
    uniq, counts = np.unique(ids, return_counts=True)
    if (counts > 1).any():
        c.fail("track_ids", f"ids must be unique, id {uniq[counts > 1][0]} repeats")
    N = ids.shape[0]
    boxes = c.real("boxes")
    if boxes.ndim != 3 or boxes.shape[1:] != (N, 4):
        c.fail("boxes", f"expected shape (T, N={N}, 4), got {_fmt_shape(boxes.shape)}")
    T = boxes.shape[0]
    if T < 2:
        c.fail("boxes", f"a sequence needs T >= 2 frames, got T={T}")
    _check_nan_pattern(c, "boxes", boxes, ids)
    obs = np.isfinite(boxes[..., 0])
    inverted = obs & ((boxes[..., 2] <= boxes[..., 0]) | (boxes[..., 3] <= boxes[..., 1]))
    if inverted.any():
        t, n = np.argwhere(inverted)[0]
        b = boxes[t, n]
        c.fail("boxes", f"frame {t}, track {n} (id {ids[n]}): inverted box "
                        f"[u_min, v_min, u_max, v_max] = {b.tolist()} (needs u_max > u_min "
                        "and v_max > v_min)")
    seq = Sequence(dt=dt, intrinsics=K.copy(), image_size=size.copy(), camera_height=cam_h,
                   pedestrian_height=ped_h, track_ids=ids.copy(), boxes=boxes.copy())
    if "gt_camera" in arrays:
        g = c.real("gt_camera", (T, 3))
        c.all_finite("gt_camera", g, ("frame", "column"))
        seq.gt_camera = g.copy()
    if "gt_positions" in arrays:
        g = c.real("gt_positions", (T, N, 2))
        # NaN where a box is observed is valid: a tracker's false track (no person there)
        _check_nan_pattern(c, "gt_positions", g, ids)
        seq.gt_positions = g.copy()
    if "frame_ids" in arrays:
        seq.frame_ids = c.integer("frame_ids", (T,)).copy()
    if "scene" in arrays:
        seq.scene = c.string("scene")
    if "observer_id" in arrays:
        v = arrays["observer_id"]
        seq.observer_id = c.string("observer_id") if v.dtype.kind in "US" else int(
            c.integer("observer_id", ()))
    if "odometry" in arrays or "odometry_sigma" in arrays:
        seq.odometry, seq.odometry_sigma = _check_odometry(c, T)
    known = set(_SEQ_REQUIRED) | set(_SEQ_OPTIONAL)
    seq.extras = {k: v for k, v in arrays.items() if k not in known}
    if "bottom_cut" in arrays:
        seq.extras["bottom_cut"] = _check_bottom_cut(c, seq.boxes.shape[:2])
    return seq


def _check_bottom_cut(c: _Checker, shape: tuple[int, int]) -> np.ndarray:
    """``bottom_cut`` (T, N) bool, which ``import-mot`` writes when it moves the boxes: the
    boxes the frame's bottom border cut, judged on the boxes as the camera drew them."""
    v = c.a["bottom_cut"]
    if v.dtype.kind != "b":
        c.fail("bottom_cut", f"expected a bool dtype, got {v.dtype}")
    if v.shape != shape:
        c.fail("bottom_cut", f"expected shape {_fmt_shape(shape)} (T, N) as 'boxes', got "
               f"{_fmt_shape(v.shape)}")
    return v


def _check_odometry(c: _Checker, T: int) -> tuple[np.ndarray, np.ndarray]:
    """FORMAT.md's ``odometry`` (T-1, 3) and ``odometry_sigma`` (3,): both or neither; a row
    all NaN (no reading) or NaN in ``dx, dy`` only (rotation only); sigma finite and > 0."""
    if "odometry" not in c.a:
        c.fail("odometry_sigma", "given without 'odometry'")
    if "odometry_sigma" not in c.a:
        c.fail("odometry", "needs 'odometry_sigma' (the per-step noise of [dx, dy, dyaw])")
    odo = c.real("odometry", (T - 1, 3))
    sig = c.real("odometry_sigma", (3,))
    if not np.isfinite(sig).all() or (sig <= 0).any():
        c.fail("odometry_sigma", f"must be 3 finite numbers > 0, got {sig.tolist()}")
    if np.isinf(odo).any():
        t = int(np.argwhere(np.isinf(odo))[0][0])
        c.fail("odometry", f"step {t} (frame {t} -> {t + 1}): infinite value {odo[t].tolist()}")
    nan = np.isnan(odo)
    ok = nan.all(1) | ~nan.any(1) | (nan[:, 0] & nan[:, 1] & ~nan[:, 2])
    if not ok.all():
        t = int(np.flatnonzero(~ok)[0])
        c.fail("odometry", f"step {t} (frame {t} -> {t + 1}): {odo[t].tolist()} (a row is all "
                           "NaN, all finite, or NaN in dx, dy only)")
    return odo.copy(), sig.copy()


def load_sequence(path: str | os.PathLike) -> Sequence:
    """Read and validate a ``sequence.npz`` (``allow_pickle=False``)."""
    return validate_sequence_arrays(read_npz(path), where=str(path))


def save_sequence(seq: Sequence, path: str | os.PathLike) -> Path:
    """Validate ``seq`` and write it atomically; returns the path."""
    arrays = seq.to_arrays()
    validate_sequence_arrays(arrays, where=str(path))
    return write_npz(path, arrays)


# --------------------------------------------------------------------------- results


@dataclass
class Result:
    """An estimate for one sequence (FORMAT.md ``result.npz``).

    ``camera`` (T, 3) and ``positions`` (T, N, 2) are in the estimator's world frame (the first
    camera's ground frame), with covariances in world axes: ``camera_cov`` (T, 3, 3),
    ``positions_cov`` (T, N, 2, 2), NaN where not estimated. ``raw_*`` hold the network alone
    (refine-off) run over the same sequence with the same protocol. ``extras`` holds any other
    key (``raw_camera_cov``, ``refine_failed``, timings, ...); the documented ones are also
    properties: :attr:`estimate_kind`, :attr:`rel_positions`, :attr:`rel_positions_cov`,
    :attr:`raw_camera_cov`, :attr:`raw_positions_cov`.
    """

    track_ids: np.ndarray
    camera: np.ndarray
    positions: np.ndarray
    camera_cov: np.ndarray
    positions_cov: np.ndarray
    raw_camera: np.ndarray
    raw_positions: np.ndarray
    protocol: str
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def T(self) -> int:  # noqa: N802
        return int(self.camera.shape[0])

    @property
    def N(self) -> int:  # noqa: N802
        return int(self.positions.shape[1])

    @property
    def estimate_kind(self) -> str:
        """Which estimate the main keys hold: ``"online"`` (frame t from the boxes up to t;
        also when the key is absent, FORMAT.md), ``"smoothed"`` (fixed-lag) or ``"batch"``."""
        return str(self.extras.get("estimate_kind", "online"))

    @property
    def rel_positions(self) -> np.ndarray | None:
        """(T, N, 2) m: each track relative to its frame's camera (x forward, y left), of the
        main estimate; None in a result without it (refine off, the one-step protocol)."""
        return self.extras.get("rel_positions")

    @property
    def rel_positions_cov(self) -> np.ndarray | None:
        """(T, N, 2, 2) m^2: the covariances of :attr:`rel_positions` (no drift term)."""
        return self.extras.get("rel_positions_cov")

    @property
    def raw_camera_cov(self) -> np.ndarray | None:
        """(T, 3, 3): the network alone's camera covariances (world axes), beside
        :attr:`raw_camera`; None in a result without them."""
        return self.extras.get("raw_camera_cov")

    @property
    def raw_positions_cov(self) -> np.ndarray | None:
        """(T, N, 2, 2) m^2: the network alone's position covariances; None without them."""
        return self.extras.get("raw_positions_cov")

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {
            "format": np.array(RESULT_FORMAT),
            "track_ids": np.asarray(self.track_ids, dtype=np.int64),
            "camera": np.asarray(self.camera, dtype=np.float64),
            "positions": np.asarray(self.positions, dtype=np.float64),
            "camera_cov": np.asarray(self.camera_cov, dtype=np.float64),
            "positions_cov": np.asarray(self.positions_cov, dtype=np.float64),
            "raw_camera": np.asarray(self.raw_camera, dtype=np.float64),
            "raw_positions": np.asarray(self.raw_positions, dtype=np.float64),
            "protocol": np.array(self.protocol),
        }
        for k, v in self.extras.items():
            out.setdefault(k, np.asarray(v))
        return out


_RES_REQUIRED = ("format", "track_ids", "camera", "positions", "camera_cov", "positions_cov",
                 "raw_camera", "raw_positions", "protocol")


def validate_result_arrays(arrays: dict[str, np.ndarray], where: str = "result") -> Result:
    """Check raw arrays against FORMAT.md ``result.npz`` and build a :class:`Result`."""
    c = _Checker(where, arrays)
    c.other_format(SEQUENCE_FORMAT, "a sequence file, not a result: give the .result.npz "
                   "that smooth wrote for it")
    c.require(_RES_REQUIRED)
    fmt = c.string("format")
    if fmt != RESULT_FORMAT:
        c.fail("format", f"expected '{RESULT_FORMAT}', got '{fmt}'")
    protocol = c.string("protocol")
    if protocol not in PROTOCOLS:
        c.fail("protocol", f"expected one of {PROTOCOLS}, got '{protocol}'")
    ids = c.integer("track_ids")
    if ids.ndim != 1:
        c.fail("track_ids", f"expected shape (N,), got {_fmt_shape(ids.shape)}")
    N = ids.shape[0]
    cam = c.real("camera")
    if cam.ndim != 2 or cam.shape[1] != 3:
        c.fail("camera", f"expected shape (T, 3), got {_fmt_shape(cam.shape)}")
    T = cam.shape[0]
    shapes = {"positions": (T, N, 2), "camera_cov": (T, 3, 3), "positions_cov": (T, N, 2, 2),
              "raw_camera": (T, 3), "raw_positions": (T, N, 2)}
    vals = {k: c.real(k, s) for k, s in shapes.items()}
    for k in ("raw_camera_cov", "raw_positions_cov"):
        if k in arrays:
            vals[k] = c.real(k, {"raw_camera_cov": (T, 3, 3), "raw_positions_cov": (T, N, 2, 2)}[k])
    for k in ("camera", "raw_camera"):
        v = cam if k == "camera" else vals[k]
        if np.isinf(v).any():
            c.fail(k, "infinite value")
    for k, s in (("rel_positions", (T, N, 2)), ("rel_positions_cov", (T, N, 2, 2)),
                 ("keyframe", (T,)), ("observed", (T, N)),
                 ("unseen_variance", (T, N))):  # the extras export and plots read
        if k in arrays and arrays[k].shape != s:
            c.fail(k, f"expected shape {_fmt_shape(s)}, got {_fmt_shape(arrays[k].shape)}")
    for k in ("keyframe", "observed"):  # FORMAT.md: bool (a float NaN would read as True)
        if k in arrays and arrays[k].dtype.kind != "b":
            c.fail(k, f"expected a bool dtype, got {arrays[k].dtype}")
    extras = {k: v for k, v in arrays.items() if k not in _RES_REQUIRED}
    return Result(track_ids=ids.copy(), camera=cam.copy(), positions=vals["positions"].copy(),
                  camera_cov=vals["camera_cov"].copy(),
                  positions_cov=vals["positions_cov"].copy(),
                  raw_camera=vals["raw_camera"].copy(),
                  raw_positions=vals["raw_positions"].copy(), protocol=protocol, extras=extras)


def load_result(path: str | os.PathLike) -> Result:
    """Read and validate a ``result.npz`` (``allow_pickle=False``)."""
    return validate_result_arrays(read_npz(path), where=str(path))


def save_result(res: Result, path: str | os.PathLike) -> Path:
    """Validate ``res`` and write it atomically; returns the path."""
    arrays = res.to_arrays()
    validate_result_arrays(arrays, where=str(path))
    return write_npz(path, arrays)
