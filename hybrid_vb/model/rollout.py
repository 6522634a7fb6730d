"""Inference: the online (rollout) estimator and the one-step protocol.

:class:`Engine` runs the network over a batch of sequences frame by frame. Its state is what an
online estimator knows at t - 1, in its own world frame (the first camera's ground frame). At
frame 0 the camera is the origin and the tracks come from back-projecting their boxes; nothing
ever reads a ``gt_*`` key. :meth:`Engine.predict` runs the network for one frame from any state
(the smoother injects its refined state there); :meth:`Engine.update` composes a prediction into
the next state (refine-off), propagating covariances to first order in world axes.

:func:`one_step` evaluates the paper's protocol — the t - 1 state from ground truth — batched
over all frames of all sequences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .. import geometry as geo
from ..sequence import Sequence
from .dataset import DTYPE, FrameDataset
from .features import FrameInputs, image_features

TRACK_INPUTS = ("boxes", "obs", "boxes_prev", "obs_prev", "state_pos", "state_vel", "has_state",
                "has_vel", "pos_std", "vel_std")
TRACK_OUTPUTS = ("pos", "pos_cov", "pos_chol", "vel", "vel_cov", "vel_chol", "foot",
                 "pos_world", "vel_world", "active")
FOOT_PIXEL_STD = 1.0  # px, frame-0 back-projection noise (first-order covariance)
FOOT_FLOOR_STD = 0.05  # m


@dataclass
class State:
    """Estimator state at one frame for B sequences with N track slots (world frame).

    cam [B x 3], cam_cov [B x 3 x 3] (world axes), prev_ego [B x 3] (ego-motion into this
    frame), has_prev_ego [B]; pos [B x N x 2], pos_cov [B x N x 2 x 2], vel [B x N x 2]
    (m per step, world axes), has_state / has_vel [B x N], last_obs [B x N] (frame index);
    pos_std / vel_std [B x N] (m, m per step) and ego_std [B x 3] (m, m, rad): the standard
    deviations the network is told its next inputs have (FrameInputs).
    """

    cam: torch.Tensor
    cam_cov: torch.Tensor
    prev_ego: torch.Tensor
    has_prev_ego: torch.Tensor
    pos: torch.Tensor
    pos_cov: torch.Tensor
    vel: torch.Tensor
    has_state: torch.Tensor
    has_vel: torch.Tensor
    last_obs: torch.Tensor
    pos_std: torch.Tensor
    vel_std: torch.Tensor
    ego_std: torch.Tensor


def foot_cov(foot: torch.Tensor, bearing: torch.Tensor, fx, fy, camera_height,
             sigma_px: float = FOOT_PIXEL_STD, floor: float = FOOT_FLOOR_STD) -> torch.Tensor:
    """First-order covariance [... x 2 x 2] of a foot back-projection ``(a, b)`` given pixel
    noise ``sigma_px`` on the box bottom row and column: ``a = fy h / (v - cy)`` and
    ``b = -a (u - cx) / fx``."""
    a = foot[..., 0]
    da_dv = -a * a / (fy * camera_height)  # d a / d v
    J = torch.stack([torch.stack([torch.zeros_like(a), da_dv], -1),
                     torch.stack([-a / fx, -bearing * da_dv], -1)], -2)  # d(a,b)/d(u,v)
    C = sigma_px**2 * J @ J.transpose(-1, -2)
    return C + floor**2 * torch.eye(2, dtype=foot.dtype)


def cov_std(cov: torch.Tensor) -> torch.Tensor:
    """RMS standard deviation ``sqrt(trace / 2)`` of 2x2 covariances [... x 2 x 2]."""
    return (0.5 * torch.diagonal(cov, dim1=-2, dim2=-1).sum(-1)).clamp(min=0).sqrt()


def compose_covariances(cam, cam_cov, ego, ego_cov, p_rel, p_rel_cov):
    """First-order covariances (world axes) of ``cam * ego`` and ``cam * p_rel``.

    cam [B x 3] with cam_cov [B x 3 x 3]; ego [B x 3] with ego_cov [B x 3 x 3] (its own axes);
    p_rel [B x N x 2] with p_rel_cov [B x N x 2 x 2] (camera axes). Inputs are independent.
    Returns ``(new_cam_cov [B x 3 x 3], pos_cov [B x N x 2 x 2])``.
    """
    c, s = torch.cos(cam[:, 2]), torch.sin(cam[:, 2])
    R = geo.rot2(cam[:, 2])
    dR = torch.stack([torch.stack([-s, -c], -1), torch.stack([c, -s], -1)], -2)  # dR/dyaw
    B = cam.shape[0]
    F = torch.eye(3, dtype=cam.dtype).repeat(B, 1, 1)
    F[:, :2, 2] = (dR @ ego[:, :2, None])[..., 0]
    G = torch.zeros(B, 3, 3, dtype=cam.dtype)
    G[:, :2, :2] = R
    G[:, 2, 2] = 1.0
    new_cov = F @ cam_cov @ F.transpose(1, 2) + G @ ego_cov @ G.transpose(1, 2)
    A = torch.zeros(B, p_rel.shape[1], 2, 3, dtype=cam.dtype)
    A[..., :2, :2] = torch.eye(2, dtype=cam.dtype)
    A[..., :, 2] = torch.einsum("bij,bnj->bni", dR, p_rel)
    Rn = R[:, None]
    pos_cov = (A @ cam_cov[:, None] @ A.transpose(-1, -2)
               + Rn @ p_rel_cov @ Rn.transpose(-1, -2))
    return new_cov, pos_cov


class Engine:
    """Frame-by-frame inference over B padded sequences (boxes [B x T x N x 4], NaN = none)."""

    def __init__(self, model, sequences: list[Sequence], smooth_states: bool = False):
        from .dataset import _smoothed_boxes

        self.model = model
        self.keep = model.cfg.keep_frames
        B = len(sequences)
        T = max(s.T for s in sequences)
        N = max(max(s.N for s in sequences), 1)
        boxes = np.full((B, T, N, 4), np.nan)
        for i, s in enumerate(sequences):
            b = _smoothed_boxes(s.boxes) if smooth_states else s.boxes
            boxes[i, :s.T, :s.N] = b
        self.lengths = np.array([s.T for s in sequences])
        self.n_tracks = np.array([s.N for s in sequences])
        self.obs = torch.from_numpy(np.isfinite(boxes[..., 0]))
        self.boxes = torch.from_numpy(np.nan_to_num(boxes, nan=1.0)).to(DTYPE)
        self.K = torch.from_numpy(np.stack([s.intrinsics for s in sequences])).to(DTYPE)
        self.cam_h = torch.tensor([s.camera_height for s in sequences], dtype=DTYPE)
        self.ped_h = torch.tensor([s.pedestrian_height for s in sequences], dtype=DTYPE)
        self.B, self.T, self.N = B, T, N

    # ------------------------------------------------------------------ state
    def initial_state(self) -> State:
        """Frame 0: camera at the origin, observed tracks back-projected from their feet."""
        B, N = self.B, self.N
        boxes, obs = self.frame(0)
        f = image_features(boxes, obs, self.K, self.cam_h, self.ped_h)
        cov = foot_cov(f["foot"], f["bearing"], self.K[:, None, 0, 0], self.K[:, None, 1, 1],
                       self.cam_h[:, None])
        z3 = torch.zeros(B, 3, dtype=DTYPE)
        return State(cam=z3, cam_cov=torch.zeros(B, 3, 3, dtype=DTYPE), prev_ego=z3.clone(),
                     has_prev_ego=torch.zeros(B, dtype=torch.bool), pos=f["foot"], pos_cov=cov,
                     vel=torch.zeros(B, N, 2, dtype=DTYPE), has_state=obs.clone(),
                     has_vel=torch.zeros(B, N, dtype=torch.bool),
                     last_obs=torch.where(obs, 0, -(10**6)).long(),
                     pos_std=cov_std(cov), vel_std=torch.full((B, N), 0.5, dtype=DTYPE),
                     ego_std=torch.full((B, 3), 0.5, dtype=DTYPE))

    def frame(self, t: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``(boxes [B x N x 4], obs [B x N])`` of frame t (boxes 1.0 where unobserved)."""
        return self.boxes[:, t], self.obs[:, t]

    def token_order(self, active: torch.Tensor) -> torch.Tensor:
        """The order in which one sequence's ``active`` [N] slots go through the network:
        slot order (:class:`~hybrid_vb.model.stream_engine.StreamEngine`: by track id)."""
        return torch.nonzero(active).flatten()

    def inputs(self, t: int, state: State) -> FrameInputs:
        (boxes, obs), (boxes_prev, obs_prev) = self.frame(t), self.frame(t - 1)
        return FrameInputs(
            boxes=boxes, obs=obs, boxes_prev=boxes_prev,
            obs_prev=obs_prev, intrinsics=self.K, camera_height=self.cam_h,
            pedestrian_height=self.ped_h, state_pos=state.pos, state_vel=state.vel,
            has_state=state.has_state, has_vel=state.has_vel, prev_pose=state.cam,
            prev_ego=state.prev_ego, has_prev_ego=state.has_prev_ego, pos_std=state.pos_std,
            vel_std=state.vel_std, ego_std=state.ego_std)

    @torch.inference_mode()
    def predict(self, t: int, state: State) -> dict:
        """Network outputs for frame t from the state of t - 1 (see the model's forward).

        With one sequence, only the active slots go through the network, in
        :meth:`token_order` (the outputs of the others are zero); padding invariance makes
        this the same as the padded call."""
        inp = self.inputs(t, state)
        if self.B != 1:
            return self.model(inp)
        idx = self.token_order(inp.active[0])
        if idx.numel() == self.N and torch.equal(idx, torch.arange(self.N)):
            return self.model(inp)
        sub = FrameInputs(**{f: (getattr(inp, f)[:, idx] if f in TRACK_INPUTS
                                 else getattr(inp, f)) for f in inp.__dataclass_fields__})
        out = self.model(sub)
        full = {}
        for k, v in out.items():
            if k in TRACK_OUTPUTS:
                z = torch.zeros((1, self.N) + tuple(v.shape[2:]), dtype=v.dtype)
                z[:, idx] = v
                full[k] = z
            else:
                full[k] = v
        full["active"] = inp.active
        return full

    def update(self, t: int, state: State, out: dict) -> State:
        """Compose the prediction of frame t with the state of t - 1 (refine-off)."""
        obs = self.frame(t)[1]
        active = out["active"]
        if getattr(self.model, "predicts_camera", True):
            cam = geo.pose_compose(state.cam, out["ego"])
            cam_cov, pos_cov = compose_covariances(state.cam, state.cam_cov, out["ego"],
                                                   out["ego_cov"], out["pos"], out["pos_cov"])
            pos = geo.transform_from(state.cam[:, None, :], out["pos"])
            R = geo.rot2(state.cam[:, 2])[:, None]
            vel = (R @ out["vel"][..., None])[..., 0]
            ego, has_ego = out["ego"], torch.ones_like(state.has_prev_ego)
            ego_std = torch.diagonal(out["ego_cov"], dim1=-2, dim2=-1).sqrt()
        else:  # TransMotion: world-frame outputs, camera unknown
            cam = torch.full_like(state.cam, float("nan"))
            cam_cov = torch.full_like(state.cam_cov, float("nan"))
            pos, vel, pos_cov = out["pos_world"], out["vel_world"], out["pos_cov"]
            ego, has_ego = state.prev_ego, state.has_prev_ego
            ego_std = state.ego_std
        last = torch.where(obs, t, state.last_obs)
        has_state = active & ((t - last) < self.keep)
        keep = has_state[..., None]
        return State(cam=cam, cam_cov=cam_cov, prev_ego=ego, has_prev_ego=has_ego,
                     pos=torch.where(keep, pos, state.pos),
                     pos_cov=torch.where(keep[..., None], pos_cov, state.pos_cov),
                     vel=torch.where(keep, vel, state.vel), has_state=has_state,
                     has_vel=has_state & state.has_state, last_obs=last,
                     pos_std=torch.where(has_state, cov_std(out["pos_cov"]), state.pos_std),
                     vel_std=torch.where(has_state, cov_std(out["vel_cov"]), state.vel_std),
                     ego_std=ego_std)

    # ------------------------------------------------------------------ rollout
    def roll(self, start: State, predict=None, progress=None) -> list[State]:
        """Refine-off from ``start`` (the state of frame 0): the states of frames 0..T-1.
        ``predict(t, state) -> outputs`` (default: the model called on :meth:`inputs`, under
        whatever grad mode the caller set, so gradients flow through every frame)."""
        predict = predict or (lambda t, st: self.model(self.inputs(t, st)))
        hist = [start]
        for t in range(1, self.T):
            hist.append(self.update(t, hist[-1], predict(t, hist[-1])))
            if progress is not None:
                progress(t)
        return hist

    @torch.inference_mode()
    def rollout(self, progress=None) -> dict[str, np.ndarray]:
        """Autoregressive refine-off estimate. Returns numpy arrays ``camera`` [B x T x 3],
        ``camera_cov`` [B x T x 3 x 3], ``positions`` [B x T x N x 2] (NaN where not
        estimated), ``positions_cov``, ``velocities``, ``in_state`` [B x T x N]."""
        hist = self.roll(self.initial_state(), self.predict, progress)
        return states_to_numpy(hist, self.obs)


def states_to_numpy(hist: list[State], obs: torch.Tensor) -> dict[str, np.ndarray]:
    """Stack per-frame states into arrays; positions are reported where the track is active
    (observed or in the state) and NaN elsewhere."""
    cam = torch.stack([s.cam for s in hist], 1).double().numpy()
    cam_cov = torch.stack([s.cam_cov for s in hist], 1).double().numpy()
    est = torch.stack([s.has_state for s in hist], 1) | obs[:, :len(hist)]
    pos = torch.stack([s.pos for s in hist], 1).double().numpy()
    pcov = torch.stack([s.pos_cov for s in hist], 1).double().numpy()
    vel = torch.stack([s.vel for s in hist], 1).double().numpy()
    e = est.numpy()
    pos[~e] = np.nan
    pcov[~e] = np.nan
    vel[~e] = np.nan
    return {"camera": cam, "camera_cov": cam_cov, "positions": pos, "positions_cov": pcov,
            "velocities": vel,
            "in_state": torch.stack([s.has_state for s in hist], 1).numpy(),
            "pos_std": torch.stack([s.pos_std for s in hist], 1).double().numpy(),
            "vel_std": torch.stack([s.vel_std for s in hist], 1).double().numpy(),
            "ego_std": torch.stack([s.ego_std for s in hist], 1).double().numpy()}


_TRACK_KEYS = ("positions", "positions_cov", "velocities", "in_state", "pos_std", "vel_std")


def rollout_sequences(model, sequences: list[Sequence], smooth_states: bool = False,
                      batch_size: int = 64) -> list[dict[str, np.ndarray]]:
    """Refine-off rollout of each sequence (batched); per sequence, arrays cut to (T, N)."""
    order = np.argsort([s.N for s in sequences], kind="stable")
    out: list[dict | None] = [None] * len(sequences)
    for k in range(0, len(order), batch_size):
        idx = order[k:k + batch_size]
        seqs = [sequences[i] for i in idx]
        eng = Engine(model, seqs, smooth_states)
        res = eng.rollout()
        for j, i in enumerate(idx):
            T, N = seqs[j].T, seqs[j].N
            out[i] = {key: (v[j, :T, :N] if key in _TRACK_KEYS else v[j, :T])
                      for key, v in res.items()}
    return out


@torch.inference_mode()
def one_step_predictions(model, sequences: list[Sequence], smooth_states: bool = False,
                         batch_frames: int = 4096, dataset: FrameDataset | None = None
                         ) -> list[dict[str, np.ndarray]]:
    """The network's outputs for every frame t >= 1 from the ground-truth state of t - 1
    (batched over all frames). Per sequence, arrays over frames (row 0 unused): ``ego`` (T, 3),
    ``ego_cov`` (T, 3, 3) and, per track, ``pos`` / ``vel`` (T, N, 2) (camera frame of t - 1, or
    world for TransMotion), ``pos_cov`` / ``vel_cov`` (T, N, 2, 2), ``active`` (T, N); plus the
    ground-truth state used: ``prev_pose`` (T, 3) (first-camera frame)."""
    ds = dataset or FrameDataset(sequences, model.cfg.keep_frames, smooth_states)
    res = []
    for seq in sequences:
        T, N = seq.T, seq.N
        res.append({"ego": np.full((T, 3), np.nan), "ego_cov": np.full((T, 3, 3), np.nan),
                    "pos": np.full((T, N, 2), np.nan), "pos_cov": np.full((T, N, 2, 2), np.nan),
                    "vel": np.full((T, N, 2), np.nan), "vel_cov": np.full((T, N, 2, 2), np.nan),
                    "active": np.zeros((T, N), dtype=bool), "prev_pose": np.zeros((T, 3))})
    predicts_camera = getattr(model, "predicts_camera", True)
    # frames sorted by their number of tracks, so that each batch carries little padding
    order = np.argsort((ds.slots >= 0).sum(1), kind="stable")
    for k in range(0, len(ds), batch_frames):
        frames = order[k:k + batch_frames]
        b = ds.batch(frames)
        out = model(b["inputs"])
        act = out["active"].numpy() & b["valid"]
        get = {key: out[key].double().numpy() for key in ("pos_cov", "vel_cov")}
        get["pos"] = out["pos" if predicts_camera else "pos_world"].double().numpy()
        get["vel"] = out["vel" if predicts_camera else "vel_world"].double().numpy()
        ego = out["ego"].double().numpy() if predicts_camera else None
        ego_cov = out["ego_cov"].double().numpy() if predicts_camera else None
        prev_pose = b["inputs"].prev_pose.double().numpy()
        for j, f in enumerate(frames):
            i, t = ds.f_seq[f], ds.f_t[f]
            r = res[i]
            if predicts_camera:
                r["ego"][t], r["ego_cov"][t] = ego[j], ego_cov[j]
            r["prev_pose"][t] = prev_pose[j]
            sl = b["slots"][j][act[j]]
            n = (sl - ds.offsets[i]) % ds.n_tracks[i]
            for key in ("pos", "vel", "pos_cov", "vel_cov"):
                r[key][t, n] = get[key][j][act[j]]
            r["active"][t, n] = True
    return res


def one_step(model, sequences: list[Sequence], smooth_states: bool = False,
             batch_frames: int = 4096, dataset: FrameDataset | None = None
             ) -> list[dict[str, np.ndarray]]:
    """The paper's protocol: frame t estimated from the ground-truth state of t - 1, batched
    over all frames. Frame 0 is the back-projection from the (true) first camera. Returns per
    sequence ``camera`` (T, 3), ``camera_cov``, ``positions`` (T, N, 2), ``positions_cov`` in the
    first camera's frame (world axes)."""
    preds = one_step_predictions(model, sequences, smooth_states, batch_frames, dataset)
    predicts_camera = getattr(model, "predicts_camera", True)
    out = []
    for seq, p in zip(sequences, preds):
        T, N = seq.T, seq.N
        r = {"camera": np.zeros((T, 3)), "camera_cov": np.zeros((T, 3, 3)),
             "positions": np.full((T, N, 2), np.nan),
             "positions_cov": np.full((T, N, 2, 2), np.nan)}
        pos0, cov0 = frame0_backprojection(model, seq, smooth_states)
        r["positions"][0], r["positions_cov"][0] = pos0, cov0
        if T > 1:
            cam = torch.from_numpy(p["prev_pose"][1:])
            act = p["active"][1:]
            if predicts_camera:
                ego, ego_cov = torch.from_numpy(p["ego"][1:]), torch.from_numpy(p["ego_cov"][1:])
                rel = torch.from_numpy(np.nan_to_num(p["pos"][1:]))
                rel_cov = torch.from_numpy(np.nan_to_num(p["pos_cov"][1:]))
                cc, pc = compose_covariances(cam, torch.zeros(T - 1, 3, 3, dtype=cam.dtype),
                                             ego, ego_cov, rel, rel_cov)
                r["camera"][1:] = geo.pose_compose(cam, ego).numpy()
                r["camera_cov"][1:] = cc.numpy()
                pos = geo.transform_from(cam[:, None, :], rel).numpy()
                pc = pc.numpy()
            else:
                r["camera"][1:] = np.nan
                r["camera_cov"][1:] = np.nan
                pos, pc = p["pos"][1:], p["pos_cov"][1:]
            r["positions"][1:][act] = pos[act]
            r["positions_cov"][1:][act] = pc[act]
        out.append(r)
    return out


def frame0_backprojection(model, seq: Sequence, smooth_states: bool = False):
    """Frame-0 positions (N, 2) and covariances (N, 2, 2): the observed boxes back-projected
    from their feet, camera at the origin; NaN for tracks not observed at frame 0."""
    eng = Engine(model, [seq], smooth_states)
    st = eng.initial_state()
    o = seq.observed[0]
    pos = np.full((seq.N, 2), np.nan)
    cov = np.full((seq.N, 2, 2), np.nan)
    pos[o] = st.pos[0, :seq.N][o].double().numpy()
    cov[o] = st.pos_cov[0, :seq.N][o].double().numpy()
    return pos, cov


def strip_ground_truth(seqs: list[Sequence]) -> list[Sequence]:
    return [s.without_ground_truth() for s in seqs]


__all__ = ["Engine", "State", "one_step", "one_step_predictions", "rollout_sequences",
           "compose_covariances", "foot_cov", "strip_ground_truth", "frame0_backprojection"]
