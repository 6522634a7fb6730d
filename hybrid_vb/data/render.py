"""Ego-view rendering ("birdify" in reverse): a virtual camera on each pedestrian in turn.

DESIGN.md: the observer's camera sits at its ground position, heading along its smoothed
walking direction (the last heading is held while it stands), default 1280x720, horizontal FOV
120 deg, square pixels, centred principal point, 1.6 m high; pedestrians 1.7 m tall, 0.5 m wide;
visible = depth > 0.5 m and box centre inside the image. Conditions:

- ``ideal``: exact boxes, equal heights, no occlusion; one column per true pedestrian.
- ``noisy``: 1 px Gaussian noise on each box edge, true heights N(1.7, 0.07) m per pedestrian
  while the file states the assumed 1.7 m, 5 % of boxes missed; one column per pedestrian.
- ``tracked``: what a detector + multi-object tracker delivers. The noisy condition's visible
  boxes (the same draws, so the same boxes), plus false positives (person-sized phantoms,
  :func:`false_positives`), with the identities thrown away (the detections of each frame are
  shuffled) and linked by SORT (:mod:`.tracker`). The tracker runs, as it would in practice, on
  the video behind the annotations, ``video_factor`` = 10 frames per 0.4 s annotated frame
  (25 fps; :func:`video_detections`): at 2.5 Hz consecutive boxes of one person often do not
  overlap at all and IoU association breaks down. Only the annotated frames are written. One
  column per reported track: a person may be split over several columns (fragmentation), a
  column may pass from one person to another (ID switch), a column may be a false track.
  ``gt_positions`` is the true position of the person behind each reported box, NaN for a
  false positive and wherever the track is unobserved; ``gt_identity`` (T, N) int names that
  person's id (-1 false positive, -2 unobserved) and ``gt_box_heights`` (T, N) the true height
  behind each box (m; NaN unobserved). The tracker reports only confirmed tracks, so a box
  whose track is younger than ``min_hits`` video frames is missed. ``video_factor = 1`` runs
  the tracker on the annotated frames themselves.

Every parameter is written into each sequence (``render_*`` keys; ``gt_heights`` (N,) under
ideal / noisy; ``tracker_*`` keys under tracked).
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
from .tracker import TrackerConfig, track

CONDITIONS = ("ideal", "noisy", "tracked")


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


IMAGE_SIZES = ((640, 480), (960, 540), (1280, 720), (1920, 1080))  # random_cameras' choices


def random_cameras(k: int, seed: int) -> list[CameraConfig]:
    """``k`` cameras drawn from ``numpy.random.default_rng(seed)``: one of four image sizes
    (:data:`IMAGE_SIZES`), horizontal FOV uniform in 60-130 deg, height uniform in 0.8-2.2 m
    (the "many random cameras" every setting is chosen on)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(k):
        w, h = IMAGE_SIZES[int(rng.integers(len(IMAGE_SIZES)))]
        out.append(CameraConfig(image_width=w, image_height=h,
                                hfov_deg=float(rng.uniform(60, 130)),
                                camera_height=float(rng.uniform(0.8, 2.2))))
    return out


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
    # tracked: false positives present per annotated frame (Poisson mean), their mean life
    # (geometric, annotated frames), depth range at birth (m), random walk of their boxes (px
    # per annotated frame)
    false_positive_rate: float = 0.5
    false_positive_frames: float = 3.0
    false_positive_depth: tuple[float, float] = (2.0, 15.0)
    false_positive_drift_px: float = 2.0
    video_factor: int = 10  # tracked: video frames the tracker sees per annotated frame
    # tracked: SORT; its max_age and min_hits count video frames
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    heading_smooth_frames: int = 5  # centred moving average of the observer's velocity
    standing_speed: float = 0.2  # m/s; below it the observer stands and keeps its heading
    max_yaw_rate: float = 2.0  # rad/s; the camera turns towards the walking direction no faster
    min_frames: int = 8  # shorter sequences are not written
    # every box clipped to the image as a detector reports it (a near person's box is cut at
    # the border); by default a box reaches past it whole (what the shipped models learnt)
    clip_to_image: bool = False

    def __post_init__(self):
        if self.condition not in CONDITIONS:
            raise ConfigError(f"unknown condition '{self.condition}' "
                              f"(choose from {', '.join(CONDITIONS)})")
        if self.min_frames < 2:
            raise ConfigError("min_frames must be >= 2")
        if not self.false_positive_rate >= 0:
            raise ConfigError(f"false_positive_rate must be >= 0 per frame, got "
                              f"{self.false_positive_rate}")
        if not self.false_positive_frames >= 1:
            raise ConfigError(f"false_positive_frames must be >= 1, got "
                              f"{self.false_positive_frames}")
        if self.video_factor < 1:
            raise ConfigError(f"video_factor must be >= 1, got {self.video_factor}")
        lo, hi = self.false_positive_depth
        if not self.min_depth < lo <= hi:
            raise ConfigError(f"false_positive_depth must satisfy min_depth < lo <= hi, got "
                              f"{self.false_positive_depth}")

    def to_extras(self, seed: int) -> dict[str, np.ndarray]:
        """``render_*`` keys (every field; the camera's flattened) and, under ``tracked``,
        the ``tracker_*`` keys."""
        flat = asdict(self)
        cam = flat.pop("camera")
        flat.pop("tracker")
        if not flat["clip_to_image"]:  # files rendered before the option stay as they were
            del flat["clip_to_image"]
        out = {f"render_{k}": np.array(v) for k, v in flat.items()}
        out.update({f"render_{k}": np.array(v) for k, v in cam.items()})
        out["render_seed"] = np.array(int(seed))
        if self.condition == "tracked":
            out.update(self.tracker.to_extras())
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
    if cfg.condition in ("noisy", "tracked"):  # tracked starts from the very same draws
        rng = np.random.default_rng(_seed_for(seed, traj.scene, traj.ped_ids[observer],
                                              traj.frame_ids[start], T))
        boxes = boxes + cfg.box_noise_px * rng.standard_normal(boxes.shape)
        visible &= rng.random(visible.shape) >= cfg.miss_rate
        visible &= (boxes[..., 2] > boxes[..., 0]) & (boxes[..., 3] > boxes[..., 1])
    extras = cfg.to_extras(seed)
    common = dict(dt=traj.dt, intrinsics=K, image_size=np.array([W, H]),
                  camera_height=cfg.camera.camera_height,
                  pedestrian_height=cfg.pedestrian_height, gt_camera=cam,
                  frame_ids=traj.frame_ids[start:stop], scene=traj.scene,
                  observer_id=int(traj.ped_ids[observer]))
    if cfg.condition == "tracked":
        rng_tr = np.random.default_rng(_seed_for(seed, traj.scene, traj.ped_ids[observer],
                                                 traj.frame_ids[start], T, "tracked"))
        video = video_detections(cam, world, h[0], boxes, visible, cfg, rng_tr)
        ids, tboxes, gt_pos, ident, box_h = tracked_columns(
            video, world, traj.ped_ids[others], cfg.video_factor, cfg.tracker, rng_tr)
        extras["gt_identity"] = ident
        extras["gt_box_heights"] = box_h
        if cfg.clip_to_image:
            tboxes = clip_to_image(tboxes, W, H)
        return Sequence(track_ids=ids, boxes=tboxes, gt_positions=gt_pos, extras=extras,
                        **common)
    keep = visible.any(axis=0)
    cols = others[keep]
    boxes = np.where(visible[..., None], boxes, np.nan)[:, keep]
    if cfg.clip_to_image:
        boxes = clip_to_image(boxes, W, H)
    gt_pos = world[:, keep]
    extras["gt_heights"] = heights[cols].astype(np.float64)
    return Sequence(track_ids=traj.ped_ids[cols], boxes=boxes, gt_positions=gt_pos,
                    extras=extras, **common)


def clip_to_image(boxes: np.ndarray, width: float, height: float) -> np.ndarray:
    """``boxes [..., 4]`` (px) clipped to ``[0, width] x [0, height]``, as a detector reports
    a person the border cuts (NaN stays NaN)."""
    out = np.array(boxes, dtype=np.float64)
    out[..., 0::2] = np.clip(out[..., 0::2], 0.0, width)
    out[..., 1::2] = np.clip(out[..., 1::2], 0.0, height)
    return out


Detections = tuple[np.ndarray, np.ndarray, np.ndarray]  # boxes (D, 4), source (D,), heights (D,)


def video_detections(cam: np.ndarray, world: np.ndarray, heights: np.ndarray,
                     key_boxes: np.ndarray, key_visible: np.ndarray, cfg: RenderConfig,
                     rng: np.random.Generator) -> list[Detections]:
    """The detector's output on the video behind one piece (``tracked`` condition).

    The video runs ``k = cfg.video_factor`` frames per annotated frame (ETH/UCY's 0.4 s), as the
    tracker would see it: video frame ``t k`` *is* annotated frame t and holds exactly the
    noisy condition's boxes ``key_boxes (T, P, 4)`` (px) where ``key_visible (T, P)``; between
    two annotated frames the true camera ``cam (T, 3)`` is interpolated (position linearly, yaw
    along the shorter arc) and each pedestrian's position ``world (T, P, 2)`` (m) linearly where
    it is present at both ends; those boxes (true heights ``heights (P,)`` m) follow the same
    visibility rule, edge noise and miss rate as the noisy condition. The false positives of
    :func:`false_positives` run on the video's own clock.

    Returns, per video frame ((T - 1) k + 1 of them), ``(boxes (D, 4) px, source (D,),
    heights (D,) m)``: source = pedestrian column p (0..P-1) or -1 for a false positive.
    """
    T, P = key_visible.shape
    k = int(cfg.video_factor)
    F = (T - 1) * k + 1
    f = np.arange(F)
    a = np.minimum(f // k, max(T - 2, 0))
    s = ((f - a * k) / k)[:, None]
    b = np.minimum(a + 1, T - 1)
    key = f % k == 0
    dyaw = (cam[b, 2] - cam[a, 2] + np.pi) % (2 * np.pi) - np.pi
    cam_v = np.column_stack([(1 - s) * cam[a, :2] + s * cam[b, :2], cam[a, 2] + s[:, 0] * dyaw])
    world_v = (1 - s[..., None]) * world[a] + s[..., None] * world[b]
    cam_v[key], world_v[key] = cam[f[key] // k], world[f[key] // k]
    present = np.isfinite(world_v[..., 0])
    rel = geo.transform_to(cam_v[:, None, :], np.where(present[..., None], world_v, 0.0))
    K = cfg.camera.intrinsics()
    W, H = cfg.camera.image_width, cfg.camera.image_height
    with np.errstate(divide="ignore", invalid="ignore"):
        boxes = geo.box_from_ground(rel, heights[None, :], cfg.pedestrian_width,
                                    cfg.camera.camera_height, K)
        centre = geo.box_centre(boxes)
    visible = (present & (rel[..., 0] > cfg.min_depth) & (centre[..., 0] >= 0)
               & (centre[..., 0] < W) & (centre[..., 1] >= 0) & (centre[..., 1] < H))
    boxes = boxes + cfg.box_noise_px * rng.standard_normal(boxes.shape)
    visible &= rng.random(visible.shape) >= cfg.miss_rate
    visible &= (boxes[..., 2] > boxes[..., 0]) & (boxes[..., 3] > boxes[..., 1])
    boxes[key], visible[key] = key_boxes, key_visible
    fp = false_positives(cam_v, cfg, rng, k)
    out = []
    for t in range(F):
        real = np.flatnonzero(visible[t])
        out.append((np.concatenate([boxes[t, real], fp[t][0]]),
                    np.concatenate([real, np.full(fp[t][0].shape[0], -1)]).astype(np.int64),
                    np.concatenate([heights[real], fp[t][1]])))
    return out


def false_positives(cam: np.ndarray, cfg: RenderConfig, rng: np.random.Generator,
                    video_factor: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per frame of a clip with true camera ``cam (F, 3)``, the false-positive detections of
    the ``tracked`` condition; the clip runs ``video_factor`` frames per annotated frame.

    False positives are person-sized phantoms (vertical segments, height
    N(``pedestrian_height``, ``height_std``) m, ``pedestrian_width`` wide) standing still in the
    world, as a detector firing on a pillar or a poster would: each is born at a depth uniform
    in ``false_positive_depth`` (m), its box centre at a uniform column of the image. Each
    lives a geometric number of annotated frames (mean ``false_positive_frames``) and births
    are Poisson, at ``false_positive_rate / false_positive_frames`` per annotated frame, with
    ``false_positive_rate`` of them alive at the first frame: the number present per frame is
    then Poisson with mean ``false_positive_rate`` throughout (a little less, for those that
    leave the image early). Each frame a phantom is projected with the camera; its box drifts
    by a random walk (``false_positive_drift_px`` px per annotated frame, both axes), each edge
    gets ``box_noise_px`` noise, and the box is clipped to the image. A phantom dies early once
    its depth falls to ``min_depth`` or its box centre leaves the image.

    Returns a list of F pairs ``(boxes (D_t, 4) px, heights (D_t,) m)``.
    """
    K = cfg.camera.intrinsics()
    W, H = cfg.camera.image_width, cfg.camera.image_height
    fx, cx = K[0, 0], K[0, 2]
    lo, hi = cfg.false_positive_depth
    k = int(video_factor)
    life_p = 1.0 / (cfg.false_positive_frames * k)  # per video frame
    drift = cfg.false_positive_drift_px / np.sqrt(k)
    alive: list[list] = []  # [world xy (2,), height, frames left, drift (2,)]
    out = []
    for t in range(cam.shape[0]):
        mean = cfg.false_positive_rate if t == 0 else cfg.false_positive_rate * life_p
        for _ in range(int(rng.poisson(mean))):
            depth = rng.uniform(lo, hi)
            u = rng.uniform(0.0, W)
            rel = np.array([depth, -(u - cx) * depth / fx])
            alive.append([geo.transform_from(cam[t], rel),
                          cfg.pedestrian_height + cfg.height_std * rng.standard_normal(),
                          int(rng.geometric(life_p)), np.zeros(2)])
        boxes, hs, keep = [], [], []
        for ph in alive:
            rel = geo.transform_to(cam[t], ph[0])
            if rel[0] <= cfg.min_depth:
                continue
            b = geo.box_from_ground(rel, ph[1], cfg.pedestrian_width, cfg.camera.camera_height,
                                    K)
            b = b + np.tile(ph[3], 2) + cfg.box_noise_px * rng.standard_normal(4)
            ph[3] = ph[3] + drift * rng.standard_normal(2)
            ph[2] -= 1
            c = geo.box_centre(b)
            if not (0 <= c[0] < W and 0 <= c[1] < H):
                continue
            b = np.clip(b, [0, 0, 0, 0], [W, H, W, H])
            if b[2] - b[0] >= 1.0 and b[3] - b[1] >= 1.0:
                boxes.append(b)
                hs.append(ph[1])
            if ph[2] > 0:
                keep.append(ph)
        alive = keep
        out.append((np.array(boxes).reshape(-1, 4), np.array(hs, dtype=np.float64)))
    return out


def tracked_columns(video: list[Detections], world: np.ndarray, person_ids: np.ndarray,
                    video_factor: int, tracker: TrackerConfig, rng: np.random.Generator):
    """Shuffle each video frame's detections (identities dropped), track them with SORT and
    lay out, by reported track, what it reports at the annotated frames.

    ``video`` as :func:`video_detections` returns (annotated frame t = video frame
    ``t * video_factor``); ``world (T, P, 2)`` m and ``person_ids (P,)`` of the P true
    pedestrians.

    Returns ``track_ids (N,)`` (the tracks reported at some annotated frame), ``boxes
    (T, N, 4)`` px (the detection boxes, not the filter's), ``gt_positions (T, N, 2)`` m (NaN
    for a false positive or unobserved), ``gt_identity (T, N)`` (person id, -1 false positive,
    -2 unobserved) and ``gt_box_heights (T, N)`` m (NaN unobserved).
    """
    shuffled = []
    for d, src, hh in video:
        perm = rng.permutation(d.shape[0])
        shuffled.append((d[perm], src[perm], hh[perm]))
    assigned = track([d for d, _, _ in shuffled], tracker)
    T = world.shape[0]
    key = [v * int(video_factor) for v in range(T)]
    ids = np.unique(np.concatenate([assigned[f] for f in key] + [np.zeros(0, np.int64)]))
    ids = ids[ids >= 0]
    N = ids.size
    out_boxes = np.full((T, N, 4), np.nan)
    gt_pos = np.full((T, N, 2), np.nan)
    ident = np.full((T, N), -2, dtype=np.int64)
    box_h = np.full((T, N), np.nan)
    for t, f in enumerate(key):
        d, src, hh = shuffled[f]
        rep = assigned[f] >= 0
        n = np.searchsorted(ids, assigned[f][rep])
        src = src[rep]
        out_boxes[t, n] = d[rep]
        box_h[t, n] = hh[rep]
        real = src >= 0
        gt_pos[t, n[real]] = world[t, src[real]]
        ident[t, n[real]] = person_ids[src[real]]
        ident[t, n[~real]] = -1
    return ids, out_boxes, gt_pos, ident, box_h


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


def observer_lengths(scene: str, split: str, part: str) -> dict[int, int]:
    """Each observer's pedestrian id in ``part`` -> its longest piece there (frames): it is
    rendered (by :func:`render_scene`) when that is at least ``min_frames``."""
    traj = load_scene(scene)
    lo, hi = part_interval(scene, split, part, traj.positions.shape[0])
    out: dict[int, int] = {}
    for col, a, b in observer_pieces(traj, lo, hi):
        pid = int(traj.ped_ids[col])
        out[pid] = max(out.get(pid, 0), b - a)
    return out
