"""Frame samples for teacher forcing and one-step evaluation.

Every frame t >= 1 of every sequence is one sample. Its t - 1 state comes from ground truth (the
one-step protocol; teacher forcing) or, for scheduled sampling, from the model's own rollout
(:meth:`FrameDataset.set_rollout_states`). A track is in the state at t - 1 when a box of it was
seen in the last ``keep_frames`` frames up to t - 1 — the rule the online estimator applies — so
training and inference see the same tracks.

All arrays are flattened over "slots" ``(sequence, t, track)``; a batch gathers slots with
numpy fancy indexing, so no Python loop runs per frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .. import geometry as geo
from ..data.states import image_states
from ..sequence import Sequence
from .features import FrameInputs

DTYPE = torch.float32


@dataclass
class _Flat:
    boxes: np.ndarray  # (S, 4)
    obs: np.ndarray  # (S,)
    gt_pos: np.ndarray  # (S, 2), first-camera frame
    gt_has: np.ndarray  # (S,)
    in_state: np.ndarray  # (S,) bool, in the (ground-truth protocol) state at its frame


def track_membership(obs: np.ndarray, keep_frames: int) -> np.ndarray:
    """(T, N) bool: track n is in the estimator's state at t (seen within the last
    ``keep_frames`` frames up to t)."""
    T = obs.shape[0]
    last = np.full(obs.shape[1], -(10**9))
    out = np.zeros_like(obs)
    for t in range(T):
        last = np.where(obs[t], t, last)
        out[t] = (t - last) < keep_frames
    return out


class FrameDataset:
    """All frames t >= 1 of ``sequences`` (with ground truth).

    Parameters
    ----------
    sequences : list of Sequence
    keep_frames : int
        State membership rule (see module docstring).
    smooth_states : bool
        Replace box centres by causally Kalman-smoothed ones (box sizes kept).
    max_tracks : int or None
        Cap on the track slots of one frame (the nearest kept); None: no cap.
    """

    def __init__(self, sequences: list[Sequence], keep_frames: int = 5,
                 smooth_states: bool = False, max_tracks: int | None = None):
        self.sequences = sequences
        boxes, obs, pos, has, inst = [], [], [], [], []
        f_seq, f_t, self.offsets, cams = [], [], [], []
        off = 0
        for i, seq in enumerate(sequences):
            if not seq.has_ground_truth:
                raise ValueError("training / one-step sequences need ground truth")
            T, N = seq.T, seq.N
            self.offsets.append(off)
            b = seq.boxes
            if smooth_states:
                b = _smoothed_boxes(b)
            o = seq.observed
            T0 = seq.gt_camera[0]
            p = geo.transform_to(T0, seq.gt_positions)
            cams.append(geo.poses_in_first_frame(seq.gt_camera))
            g = np.isfinite(p[..., 0])
            boxes.append(np.nan_to_num(b, nan=0.0).reshape(-1, 4))
            obs.append(o.reshape(-1))
            pos.append(np.nan_to_num(p, nan=0.0).reshape(-1, 2))
            has.append(g.reshape(-1))
            inst.append((track_membership(o, keep_frames) & g).reshape(-1))
            f_seq.append(np.full(T - 1, i))
            f_t.append(np.arange(1, T))
            off += T * N

        def cat(xs, shape):
            # one zero row at the end, never a valid slot: padded slots index 0, which must
            # exist even when no sequence of the set has a track (N = 0: nobody ever seen)
            return np.concatenate(xs + [np.zeros((1,) + shape[1:])])

        self.flat = _Flat(cat(boxes, (0, 4)), cat(obs, (0,)).astype(bool), cat(pos, (0, 2)),
                          cat(has, (0,)).astype(bool), cat(inst, (0,)).astype(bool))
        self.f_seq = np.concatenate(f_seq).astype(np.int64) if f_seq else np.zeros(0, np.int64)
        self.f_t = np.concatenate(f_t).astype(np.int64) if f_t else np.zeros(0, np.int64)
        self.cams = cams
        self.offsets = np.asarray(self.offsets, dtype=np.int64)
        self.n_tracks = np.array([s.N for s in sequences], dtype=np.int64)
        self.K = np.stack([s.intrinsics for s in sequences]) if sequences else np.zeros((0, 3, 3))
        self.cam_h = np.array([s.camera_height for s in sequences])
        self.ped_h = np.array([s.pedestrian_height for s in sequences])
        self._build_slots(max_tracks)
        self.rollout = None

    def __len__(self) -> int:
        return int(self.f_seq.size)

    # ------------------------------------------------------------------ slots
    def _build_slots(self, max_tracks):
        """Per frame sample: the slot indices (at t) of its tracks = observed at t or in the
        state at t - 1, padded with -1."""
        lists = []
        for i, t in zip(self.f_seq, self.f_t):
            N, off = self.n_tracks[i], self.offsets[i]
            cur = off + t * N + np.arange(N)
            prev = cur - N
            use = self.flat.obs[cur] | self.flat.in_state[prev]
            idx = cur[use]
            if max_tracks is not None and idx.size > max_tracks:
                depth = np.where(self.flat.obs[idx], self.flat.boxes[idx, 3], 0.0)
                idx = idx[np.argsort(-depth, kind="stable")[:max_tracks]]
            lists.append(idx)
        n = max((x.size for x in lists), default=0)
        n = max(n, 1)
        self.slots = np.full((len(lists), n), -1, dtype=np.int64)
        for k, x in enumerate(lists):
            self.slots[k, :x.size] = x

    # ------------------------------------------------------------------ rollout states
    def set_rollout_states(self, est_pos, est_vel, est_state, est_has_vel, est_pos_std,
                           est_vel_std, est_cams, est_ego_std):
        """Use the model's own rollout as the t - 1 state (scheduled sampling).

        Flat slot arrays ``est_pos`` / ``est_vel`` (S, 2) (estimator frame = first camera),
        ``est_state`` / ``est_has_vel`` (S,) bool, ``est_pos_std`` / ``est_vel_std`` (S,) and per
        sequence ``est_cams`` (T, 3) and ``est_ego_std`` (T, 3)."""
        self.rollout = (est_pos, est_vel, est_state, est_has_vel, est_pos_std, est_vel_std,
                        est_cams, est_ego_std)

    # ------------------------------------------------------------------ batches
    def batch(self, frames: np.ndarray, use_rollout: bool = False) -> dict:
        """Gather frame samples ``frames`` into a padded batch (inputs + targets)."""
        slots = self.slots[frames]
        n_used = int((slots >= 0).sum(1).max()) if slots.size else 1
        slots = slots[:, :max(n_used, 1)]
        valid = slots >= 0
        s = np.where(valid, slots, 0)
        seq_i, t = self.f_seq[frames], self.f_t[frames]
        N = self.n_tracks[seq_i][:, None]
        sp, sp2 = s - N, s - 2 * N
        t2_ok = (t >= 2)[:, None]
        sp2 = np.where(t2_ok, sp2, 0)
        F = self.flat
        gt_cam_t = np.stack([self.cams[i][k] for i, k in zip(seq_i, t)])
        gt_cam_p = np.stack([self.cams[i][k - 1] for i, k in zip(seq_i, t)])
        if use_rollout and self.rollout is not None:
            e_pos, e_vel, e_state, e_hv, e_ps, e_vs, e_cams, e_es = self.rollout
            state_pos, state_vel = e_pos[sp], e_vel[sp]
            has_state = e_state[sp] & valid
            has_vel = e_hv[sp] & has_state
            prev_pose = np.stack([e_cams[i][k - 1] for i, k in zip(seq_i, t)])
            pp2 = np.stack([e_cams[i][max(k - 2, 0)] for i, k in zip(seq_i, t)])
            pos_std, vel_std = e_ps[sp], e_vs[sp]
            ego_std = np.stack([e_es[i][k - 1] for i, k in zip(seq_i, t)])
        else:
            state_pos = F.gt_pos[sp]
            state_vel = F.gt_pos[sp] - F.gt_pos[sp2]
            has_state = F.in_state[sp] & valid
            has_vel = F.in_state[sp2] & t2_ok & has_state
            prev_pose = gt_cam_p
            pp2 = np.stack([self.cams[i][max(k - 2, 0)] for i, k in zip(seq_i, t)])
            pos_std = vel_std = np.zeros(slots.shape)
            ego_std = np.zeros((len(frames), 3))
        prev_ego = geo.pose_between(pp2, prev_pose)
        inputs = dict(
            boxes=F.boxes[s], obs=F.obs[s] & valid, boxes_prev=F.boxes[sp],
            obs_prev=F.obs[sp] & valid, intrinsics=self.K[seq_i],
            camera_height=self.cam_h[seq_i], pedestrian_height=self.ped_h[seq_i],
            state_pos=state_pos, state_vel=state_vel, has_state=has_state, has_vel=has_vel,
            prev_pose=prev_pose, prev_ego=prev_ego, has_prev_ego=t >= 2, pos_std=pos_std,
            vel_std=vel_std, ego_std=ego_std)
        gt_now, gt_prev = F.gt_pos[s], F.gt_pos[sp]
        has_now = F.gt_has[s] & valid
        has_v = has_now & F.gt_has[sp]
        R = geo.rot2(gt_cam_p[:, 2])
        targets = dict(
            ego_gt=geo.pose_between(gt_cam_p, gt_cam_t),
            pos_gt=geo.transform_to(gt_cam_p[:, None, :], gt_now),
            vel_gt=np.einsum("bji,bnj->bni", R, gt_now - gt_prev),
            has_pos_gt=has_now, has_vel_gt=has_v,
            pos_world_gt=gt_now, vel_world_gt=gt_now - gt_prev)
        out = {k: _tensor(v) for k, v in targets.items()}
        out["inputs"] = FrameInputs(**{k: _tensor(v) for k, v in inputs.items()})
        out["slots"] = slots
        out["valid"] = valid
        out["frames"] = frames
        return out


def map_batch(batch: dict, fn) -> dict:
    """A batch of :meth:`FrameDataset.batch` with ``fn`` applied to every entry, the fields of
    its inputs included."""
    out = {k: fn(v) for k, v in batch.items() if k != "inputs"}
    out["inputs"] = FrameInputs(**{k: fn(v) for k, v in batch["inputs"].__dict__.items()})
    return out


def select_rows(batch: dict, rows) -> dict:
    """The frames ``rows`` (index array or slice) of a batch of :meth:`FrameDataset.batch`:
    every entry, the inputs included, indexed along its first (frame) axis; the track-slot
    padding is kept as it is."""
    return map_batch(batch, lambda v: v[rows])


def _tensor(x) -> torch.Tensor:
    x = np.asarray(x)
    if x.dtype == bool:
        return torch.from_numpy(x.copy())
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))


def _smoothed_boxes(boxes: np.ndarray) -> np.ndarray:
    """Boxes whose centres are replaced by Kalman-smoothed centres (sizes kept)."""
    s = image_states(boxes, smooth=True)
    c = geo.box_centre(boxes)
    shift = s[..., :2] - c
    out = boxes.copy()
    out[..., 0::2] += shift[..., :1]
    out[..., 1::2] += shift[..., 1:2]
    return out


def perturb_inputs(inp: FrameInputs, cfg, gen: torch.Generator) -> FrameInputs:
    """Perturb the t - 1 state of a share ``cfg.perturb_prob`` of the frames, as rollout
    errors would: a rigid error of the whole state relative to the camera (via the camera pose),
    per-track position and velocity noise, and noise on the previous ego-motion. Strength is
    scaled per frame by ``u ~ U(0, 1)``."""
    B, N = inp.obs.shape
    dt = inp.state_pos.dtype
    pick = (torch.rand(B, generator=gen) < cfg.perturb_prob).to(dt)
    u = torch.rand(B, generator=gen).to(dt) * pick
    n = lambda *shape: torch.randn(*shape, generator=gen, dtype=dt)  # noqa: E731
    pose = inp.prev_pose + u[:, None] * n(B, 3) * inp.state_pos.new_tensor(
        [cfg.perturb_pos, cfg.perturb_pos, 0.03])
    depth_scale = 1.0 + 0.1 * (inp.state_pos - inp.prev_pose[:, None, :2]).norm(dim=-1)
    pos = inp.state_pos + (u[:, None] * depth_scale)[..., None] * n(B, N, 2) * cfg.perturb_pos
    # a velocity shared by the whole crowd is indistinguishable from a camera velocity error:
    # shift every track's velocity by -c and the previous ego-motion by +c
    common = u[:, None] * n(B, 2) * cfg.perturb_common
    R = geo.rot2(inp.prev_pose[:, 2])
    vel = inp.state_vel + u[:, None, None] * n(B, N, 2) * cfg.perturb_vel - common[:, None]
    ego = inp.prev_ego + u[:, None] * n(B, 3) * cfg.perturb_ego
    ego = torch.cat([ego[:, :2] + torch.einsum("bji,bj->bi", R, common), ego[:, 2:]], -1)
    # the stds the estimator would report for such a state
    depth = (inp.state_pos - inp.prev_pose[:, None, :2]).norm(dim=-1)
    pos_std = u[:, None] * cfg.perturb_pos * (depth_scale**2 + 1.0
                                               + (0.03 * depth / cfg.perturb_pos) ** 2).sqrt()
    vel_std = u[:, None] * (cfg.perturb_vel**2 + cfg.perturb_common**2) ** 0.5 + 0 * pos_std
    ego_std = u[:, None] * inp.prev_ego.new_tensor(
        [(cfg.perturb_ego**2 + cfg.perturb_common**2) ** 0.5] * 2 + [cfg.perturb_ego])
    return FrameInputs(**{**inp.__dict__, "prev_pose": pose, "state_pos": pos,
                          "state_vel": vel, "prev_ego": ego,
                          "pos_std": torch.maximum(inp.pos_std, pos_std),
                          "vel_std": torch.maximum(inp.vel_std, vel_std),
                          "ego_std": torch.maximum(inp.ego_std, ego_std)})
