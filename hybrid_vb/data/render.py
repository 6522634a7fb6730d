"""Ego-view rendering ("birdify" in reverse): a virtual camera on each pedestrian in turn.

DESIGN.md: the observer's camera sits at its ground position, heading along its smoothed
walking direction (the last heading is held while it stands), default 1280x720, horizontal FOV
120 deg, square pixels, centred principal point, 1.6 m high; pedestrians 1.7 m tall, 0.5 m wide;
visible = depth > 0.5 m and box centre inside the image. Conditions: ``ideal`` (exact boxes,
equal heights, no occlusion) and ``noisy`` (1 px Gaussian noise on each box edge, true heights
N(1.7, 0.07) m per pedestrian while the file states the assumed 1.7 m, 5 % of boxes missed).
Every parameter is written into each sequence (``render_*`` keys, ``gt_heights``).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field

import numpy as np

from .. import geometry as geo
from ..errors import ConfigError
from ..sequence import Sequence
from .eth_ucy import Trajectories, load_scene
from .splits import part_interval

CONDITIONS = ("ideal", "noisy")


@dataclass(frozen=True)
class CameraConfig:
    """The virtual camera. Square pixels, principal point at the image centre."""

    image_width: int = 1280
    image_height: int = 720
    hfov_deg: float = 120.0  # horizontal field of view
    camera_height: float = 1.6  # optical centre above ground, m

    def intrinsics(self) -> np.ndarray:
        """(3, 3) pinhole matrix in pixels."""
        if not (0.0 < self.hfov_deg < 180.0):
            raise ConfigError(f"--fov must lie in (0, 180) degrees, got {self.hfov_deg}")
        if self.image_width <= 0 or self.image_height <= 0:
            raise ConfigError(f"image size must be positive, got {self.image_width}x"
                              f"{self.image_height}")
        if not self.camera_height > 0:
            raise ConfigError(f"camera height must be > 0 m, got {self.camera_height}")
        f = 0.5 * self.image_width / math.tan(math.radians(0.5 * self.hfov_deg))
        return np.array([[f, 0.0, 0.5 * self.image_width],
                         [0.0, f, 0.5 * self.image_height],
                         [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class RenderConfig:
    """Everything that decides the pixels; stored in each file as ``render_*`` keys."""

    camera: CameraConfig = field(default_factory=CameraConfig)
    condition: str = "ideal"
    pedestrian_height: float = 1.7  # assumed (and, in ideal, true) height, m
    pedestrian_width: float = 0.5  # m
    min_depth: float = 0.5  # visible only beyond this depth, m
    box_noise_px: float = 1.0  # noisy: std of each box edge, px
    height_std: float = 0.07  # noisy: std of the true heights around pedestrian_height, m
    miss_rate: float = 0.05  # noisy: share of visible boxes dropped
    heading_smooth_frames: int = 5  # centred moving average of the observer's velocity
    standing_speed: float = 0.2  # m/s; below it the observer stands and keeps its heading
    max_yaw_rate: float = 2.0  # rad/s; the camera turns towards the walking direction no faster
    min_frames: int = 8  # shorter sequences are not written

    def __post_init__(self):
        if self.condition not in CONDITIONS:
            raise ConfigError(f"unknown condition '{self.condition}' "
                              f"(choose from {', '.join(CONDITIONS)})")
        if self.min_frames < 2:
            raise ConfigError("min_frames must be >= 2")

    def to_extras(self, seed: int) -> dict[str, np.ndarray]:
        flat = asdict(self)
        cam = flat.pop("camera")
        out = {f"render_{k}": np.array(v) for k, v in flat.items()}
        out.update({f"render_{k}": np.array(v) for k, v in cam.items()})
        out["render_seed"] = np.array(int(seed))
        return out


def observer_headings(positions: np.ndarray, dt: float, smooth_frames: int,
                      standing_speed: float, max_yaw_rate: float | None = None) -> np.ndarray:
    """Camera yaw ``(T,)`` (rad) along the observer's smoothed walking direction.

    ``positions (T, 2)`` metres. Velocity by central differences, smoothed with a centred
    moving average of ``smooth_frames``; where the speed is below ``standing_speed`` (m/s) the
    last heading is held (leading standing frames take the first walking heading). An observer
    that never walks looks along its overall displacement (or +x). With ``max_yaw_rate``
    (rad/s) the camera turns towards that direction no faster than this: a person stepping
    back does not spin the camera around within one frame.
    """
    yaw = _walking_direction(positions, dt, smooth_frames, standing_speed)
    if max_yaw_rate is None or yaw.size < 2:
        return yaw
    step = max_yaw_rate * dt
    out = np.empty_like(yaw)
    out[0] = yaw[0]
    for t in range(1, yaw.size):
        d = (yaw[t] - out[t - 1] + np.pi) % (2 * np.pi) - np.pi
        out[t] = out[t - 1] + np.clip(d, -step, step)
    return (out + np.pi) % (2 * np.pi) - np.pi


def _walking_direction(positions, dt, smooth_frames, standing_speed) -> np.ndarray:
    T = positions.shape[0]
    vel = np.gradient(positions, axis=0) / dt if T > 1 else np.zeros_like(positions)
    k = max(1, int(smooth_frames))
    csum = np.concatenate([np.zeros((1, 2)), np.cumsum(vel, axis=0)])
    lo = np.clip(np.arange(T) - k // 2, 0, T)
    hi = np.clip(np.arange(T) + k - k // 2, 0, T)
    vs = (csum[hi] - csum[lo]) / (hi - lo)[:, None]
    moving = np.hypot(vs[:, 0], vs[:, 1]) >= standing_speed
    if not moving.any():
        d = positions[-1] - positions[0]
        return np.full(T, math.atan2(d[1], d[0]) if np.hypot(*d) > 1e-9 else 0.0)
    yaw = np.arctan2(vs[:, 1], vs[:, 0])
    idx = np.where(moving, np.arange(T), -1)
    idx = np.maximum.accumulate(idx)  # last walking frame at or before t
    idx[idx < 0] = np.flatnonzero(moving)[0]
    return yaw[idx]


def _seed_for(seed: int, *parts) -> np.random.SeedSequence:
    words = [int(seed) & 0xFFFFFFFF]
    for p in parts:
        words.append(zlib.crc32(str(p).encode()) if isinstance(p, str) else int(p) & 0xFFFFFFFF)
    return np.random.SeedSequence(words)


def scene_heights(traj: Trajectories, cfg: RenderConfig, seed: int) -> np.ndarray:
    """True height (m) of every pedestrian of the scene: one draw per person, so that the same
    person has the same height in every observer's view."""
    if cfg.condition == "ideal":
        return np.full(traj.ped_ids.size, cfg.pedestrian_height)
    rng = np.random.default_rng(_seed_for(seed, traj.scene, "heights"))
    return cfg.pedestrian_height + cfg.height_std * rng.standard_normal(traj.ped_ids.size)


def render_piece(traj: Trajectories, observer: int, start: int, stop: int, cfg: RenderConfig,
                 heights: np.ndarray, seed: int) -> Sequence | None:
    """Render the observer (column ``observer`` of ``traj``) over steps ``[start, stop)``.

    Returns ``None`` when the piece is shorter than ``cfg.min_frames``. The observer must be
    present at every step of the piece.
    """
    T = stop - start
    if T < cfg.min_frames:
        return None
    cam_xy = traj.positions[start:stop, observer]
    yaw = observer_headings(cam_xy, traj.dt, cfg.heading_smooth_frames, cfg.standing_speed,
                            cfg.max_yaw_rate)
    cam = np.column_stack([cam_xy, yaw])
    others = np.delete(np.arange(traj.ped_ids.size), observer)
    world = traj.positions[start:stop][:, others]  # (T, P, 2)
    present = np.isfinite(world[..., 0])
    rel = geo.transform_to(cam[:, None, :], np.where(present[..., None], world, 0.0))
    K = cfg.camera.intrinsics()
    W, H = cfg.camera.image_width, cfg.camera.image_height
    h = heights[others][None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        boxes = geo.box_from_ground(rel, h, cfg.pedestrian_width, cfg.camera.camera_height, K)
        centre = geo.box_centre(boxes)
    visible = (present & (rel[..., 0] > cfg.min_depth) & (centre[..., 0] >= 0)
               & (centre[..., 0] < W) & (centre[..., 1] >= 0) & (centre[..., 1] < H))
    if cfg.condition == "noisy":
        rng = np.random.default_rng(_seed_for(seed, traj.scene, traj.ped_ids[observer],
                                              traj.frame_ids[start], T))
        boxes = boxes + cfg.box_noise_px * rng.standard_normal(boxes.shape)
        visible &= rng.random(visible.shape) >= cfg.miss_rate
        visible &= (boxes[..., 2] > boxes[..., 0]) & (boxes[..., 3] > boxes[..., 1])
    keep = visible.any(axis=0)
    cols = others[keep]
    boxes = np.where(visible[..., None], boxes, np.nan)[:, keep]
    gt_pos = world[:, keep]
    extras = cfg.to_extras(seed)
    extras["gt_heights"] = heights[cols].astype(np.float64)
    return Sequence(dt=traj.dt, intrinsics=K, image_size=np.array([W, H]),
                    camera_height=cfg.camera.camera_height,
                    pedestrian_height=cfg.pedestrian_height, track_ids=traj.ped_ids[cols],
                    boxes=boxes, gt_camera=cam, gt_positions=gt_pos,
                    frame_ids=traj.frame_ids[start:stop], scene=traj.scene,
                    observer_id=int(traj.ped_ids[observer]), extras=extras)


def observer_pieces(traj: Trajectories, lo: int, hi: int) -> list[tuple[int, int, int]]:
    """``(observer column, start, stop)`` of every observer track cut to steps ``[lo, hi)``."""
    pres = np.isfinite(traj.positions[lo:hi, :, 0])
    out = []
    for col in range(pres.shape[1]):
        steps = np.flatnonzero(pres[:, col])
        if steps.size == 0:
            continue
        # tracks are contiguous in the files; split defensively at any gap
        breaks = np.flatnonzero(np.diff(steps) > 1)
        for seg in np.split(steps, breaks + 1):
            out.append((col, lo + int(seg[0]), lo + int(seg[-1]) + 1))
    return out


def render_scene(scene: str, split: str, part: str, cfg: RenderConfig,
                 seed: int = 0) -> Iterator[Sequence]:
    """Every sequence of ``part`` of ``scene`` under ``split``, observer by observer."""
    traj = load_scene(scene)
    lo, hi = part_interval(scene, split, part, traj.positions.shape[0])
    heights = scene_heights(traj, cfg, seed)
    for col, start, stop in observer_pieces(traj, lo, hi):
        seq = render_piece(traj, col, start, stop, cfg, heights, seed)
        if seq is not None:
            seq.extras["split"] = np.array(split)
            seq.extras["part"] = np.array(part)
            yield seq


def count_pieces(scene: str, split: str, part: str, min_frames: int = 8) -> int:
    traj = load_scene(scene)
    lo, hi = part_interval(scene, split, part, traj.positions.shape[0])
    return sum(1 for _, a, b in observer_pieces(traj, lo, hi) if b - a >= min_frames)
