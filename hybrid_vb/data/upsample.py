"""Higher-frame-rate versions of rendered sequences (``python -m hybrid_vb.data upsample``).

ETH/UCY is annotated every 0.4 s; video runs at 25 or 30 fps. :func:`upsample_sequence` renders
``factor - 1`` frames between each pair of frames of a rendered sequence: the true camera pose
interpolated on SE(2), each pedestrian's true position linearly (where it is present at both
ends), then boxes by the same projection, visibility rule and noise model as the source file's
``render_*`` keys (1 px edge noise and 5 % misses under ``noisy``, fresh seeded draws). The
source frames keep their boxes exactly, so frame ``k * factor`` of the output *is* frame ``k`` of
the input: a 25 fps run and the 2.5 Hz run of the same trajectories see the same keyframes.
A file's odometry is split in the same way (:func:`split_odometry`): each reading becomes
``factor`` equal sub-steps that compose to it; its ``odometry_*`` simulator keys stay as they
were, about the source's steps (``source_dt``).
"""

from __future__ import annotations

import zlib

import numpy as np

from .. import geometry as geo
from ..errors import ConfigError
from ..sequence import Sequence

_NEEDED = ("gt_heights", "render_pedestrian_width", "render_min_depth", "render_condition")


def split_odometry(odometry: np.ndarray, sigma: np.ndarray, factor: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """FORMAT.md's readings (T-1, 3) of steps ``dt`` -> ((T-1) * factor, 3) of steps ``dt /
    factor``, and their per-step sigma. Each reading becomes ``factor`` equal sub-steps
    whose SE(2) composition is the reading: the constant twist ``Exp(Log(step) / factor)``
    (the motion at a steady speed and turn rate, as the true camera is interpolated); a
    gyroscope's row (NaN dx, dy) its wrapped yaw / factor with NaN translation; a row without
    a reading stays NaN. The sigma is ``sigma / sqrt(factor)``: the sub-steps' noises summed
    in quadrature over a source step give the stated one (per axis, leaving out the turn of
    the sub-steps' axes within the step, nothing where ``sigma_x == sigma_y``)."""
    odo = np.asarray(odometry, dtype=np.float64)
    full = np.isfinite(odo).all(1)
    gyro = ~full & np.isfinite(odo[:, 2])
    sub = np.full_like(odo, np.nan)
    sub[full] = geo.pose_exp(geo.pose_log(odo[full]) / factor)
    sub[gyro, 2] = geo.wrap_angle(odo[gyro, 2]) / factor
    return (np.repeat(sub, factor, axis=0),
            np.asarray(sigma, dtype=np.float64) / np.sqrt(factor))


def check_upsample(seq: Sequence, factor: int, where: str = "sequence") -> None:
    """Raise a one-line :class:`ConfigError` unless :func:`upsample_sequence` can render
    ``seq``: before any file is written."""
    if factor < 1:
        raise ConfigError(f"--factor must be >= 1, got {factor}")
    if not seq.has_ground_truth:
        raise ConfigError(f"{where}: upsampling renders from the ground truth; this file has "
                          "none")
    missing = [k for k in _NEEDED if k not in seq.extras]
    if missing:
        raise ConfigError(f"{where}: missing key '{missing[0]}': only files written by "
                          "'python -m hybrid_vb.data build' can be upsampled")
    cond = str(seq.extras["render_condition"])
    if cond not in ("ideal", "noisy"):
        raise ConfigError(f"{where}: condition '{cond}' cannot be upsampled (ideal or noisy)")


def upsample_sequence(seq: Sequence, factor: int, seed: int = 0,
                      where: str = "sequence") -> Sequence:
    """``seq`` (T frames, ``dt``) -> ``(T - 1) * factor + 1`` frames ``dt / factor`` apart.

    Needs the ground truth and the render keys of a file written by ``data build`` (true
    heights ``gt_heights`` (N,), ``render_*``; :func:`check_upsample`); ``frame_ids`` become
    the output frame numbers ``0 .. T' - 1`` and the source ones are kept as
    ``source_frame_ids``; ``odometry`` is split (:func:`split_odometry`)."""
    check_upsample(seq, factor, where)
    cond = str(seq.extras["render_condition"])
    T = seq.T
    T2 = (T - 1) * factor + 1
    a = np.minimum(np.arange(T2) // factor, T - 2)
    s = (np.arange(T2) - a * factor) / factor
    cam = geo.pose_interpolate(seq.gt_camera[a], seq.gt_camera[a + 1], s)
    pos = (1 - s)[:, None, None] * seq.gt_positions[a] + s[:, None, None] * seq.gt_positions[a + 1]
    at_src = np.arange(T2) % factor == 0
    cam[at_src] = seq.gt_camera[np.arange(T2)[at_src] // factor]
    pos[at_src] = seq.gt_positions[np.arange(T2)[at_src] // factor]

    present = np.isfinite(pos[..., 0])
    rel = geo.transform_to(cam[:, None, :], np.where(present[..., None], pos, 0.0))
    K = seq.intrinsics
    W, H = (int(v) for v in seq.image_size)
    h = np.asarray(seq.extras["gt_heights"], dtype=np.float64)[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        boxes = geo.box_from_ground(rel, h, float(seq.extras["render_pedestrian_width"]),
                                    seq.camera_height, K)
        centre = geo.box_centre(boxes)
    visible = (present & (rel[..., 0] > float(seq.extras["render_min_depth"]))
               & (centre[..., 0] >= 0) & (centre[..., 0] < W)
               & (centre[..., 1] >= 0) & (centre[..., 1] < H))
    if cond == "noisy":
        tag = f"{seq.scene}/{seq.observer_id}/{'' if seq.frame_ids is None else seq.frame_ids[0]}"
        rng = np.random.default_rng(np.random.SeedSequence(
            [int(seed) & 0xFFFFFFFF, int(factor), zlib.crc32(tag.encode())]))
        boxes = boxes + float(seq.extras.get("render_box_noise_px", 1.0)) * \
            rng.standard_normal(boxes.shape)
        visible &= rng.random(visible.shape) >= float(seq.extras.get("render_miss_rate", 0.05))
        visible &= (boxes[..., 2] > boxes[..., 0]) & (boxes[..., 3] > boxes[..., 1])
    boxes = np.where(visible[..., None], boxes, np.nan)
    boxes[at_src] = seq.boxes  # the source frames exactly as they were
    extras = {k: v for k, v in seq.extras.items() if not (np.ndim(v) >= 1 and k != "gt_heights")}
    extras["upsample_factor"] = np.array(int(factor))
    extras["upsample_seed"] = np.array(int(seed))
    extras["source_dt"] = np.array(float(seq.dt))
    if seq.frame_ids is not None:
        extras["source_frame_ids"] = np.asarray(seq.frame_ids, dtype=np.int64)
    odo = sigma = None
    if seq.odometry is not None:
        odo, sigma = split_odometry(seq.odometry, seq.odometry_sigma, factor)
    return Sequence(dt=seq.dt / factor, intrinsics=K.copy(), image_size=seq.image_size.copy(),
                    camera_height=seq.camera_height, pedestrian_height=seq.pedestrian_height,
                    track_ids=seq.track_ids.copy(), boxes=boxes, gt_camera=cam,
                    gt_positions=np.where(present[..., None], pos, np.nan),
                    frame_ids=np.arange(T2), scene=seq.scene, observer_id=seq.observer_id,
                    extras=extras, odometry=odo, odometry_sigma=sigma)
