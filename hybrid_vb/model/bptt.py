"""Training on the model's own rollouts: backpropagation through K frames (truncated BPTT).

Teacher forcing shows the network the true t - 1 state; in a rollout it reads its own, and its
error in the common velocity (camera and crowd moving together, invisible in the boxes) is
carried forward frame after frame. Here a training sample is a window of K + 1 frames of a
training sequence, started from the model's own (detached) rollout state at the window's first
frame — the state it would really have there — and rolled K frames forward through
:class:`~hybrid_vb.model.rollout.Engine` with gradients. The loss is what the user scores: the
camera's motion and every pedestrian's position since the window start, against the truth, so
the network learns not to carry its speed error forward.

:class:`RolloutWindows` holds the windows and the stored rollout states (refreshed every few
hundred steps); :func:`window_loss` rolls a batch of windows and returns the loss terms.
"""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import torch

from .. import geometry as geo
from ..sequence import Sequence
from .dataset import DTYPE
from .rollout import Engine, State

# State fields by layout: per sequence and frame (x 3 / 3 x 3), per track slot
_PER_SEQ = ("cam", "cam_cov", "prev_ego", "has_prev_ego", "ego_std")
_PAD = {"last_obs": -(10**6), "vel_std": 0.5}  # slot padding other than 0 / False


def _stack_states(hist: list[State]) -> dict[str, torch.Tensor]:
    """Per field, the states of every frame stacked on axis 1: [B x T x ...]."""
    return {f.name: torch.stack([getattr(s, f.name) for s in hist], 1) for f in fields(State)}


def _window(seq: Sequence, t0: int, K: int) -> Sequence:
    """Frames ``t0 .. t0 + K`` of ``seq`` as a sequence of its own (ground truth kept)."""
    sl = slice(t0, t0 + K + 1)
    return replace(seq, boxes=seq.boxes[sl], gt_camera=seq.gt_camera[sl],
                   gt_positions=seq.gt_positions[sl], frame_ids=None, extras={},
                   odometry=None, odometry_sigma=None)


class RolloutWindows:
    """Windows of ``K + 1`` frames of ``sequences`` (with ground truth), each to be started
    from the model's rollout state at its first frame (:meth:`refresh` computes those)."""

    def __init__(self, sequences: list[Sequence], K: int):
        if K < 1:
            raise ValueError("a rollout window needs K >= 1 frames")
        self.sequences, self.K = sequences, K
        self.starts = np.array([(i, t0) for i, s in enumerate(sequences)
                                for t0 in range(0, s.T - K)], dtype=np.int64).reshape(-1, 2)
        self.states: list[dict[str, torch.Tensor]] | None = None

    def __len__(self) -> int:
        return len(self.starts)

    @torch.no_grad()
    def refresh(self, model, batch_size: int = 64) -> None:
        """Roll the (CPU) model over every sequence, refine-off, and keep its state at every
        frame: per sequence, per State field, a tensor [T x ...] (track fields [T x N x ...])."""
        was_training = model.training
        model.eval()
        seqs = self.sequences
        order = np.argsort([s.N for s in seqs], kind="stable")
        self.states = [None] * len(seqs)
        for k in range(0, len(order), batch_size):
            idx = order[k:k + batch_size]
            group = [seqs[i] for i in idx]
            eng = Engine(model, group)
            stacked = _stack_states(eng.roll(eng.initial_state()))
            for j, i in enumerate(idx):
                T, N = group[j].T, group[j].N
                self.states[i] = {k: (v[j, :T] if k in _PER_SEQ else v[j, :T, :N]).clone()
                                  for k, v in stacked.items()}
        model.train(was_training)

    def sample(self, rng: np.random.Generator, n: int) -> tuple[list[Sequence], State]:
        """``n`` random windows: their sequences and their (detached) start states, padded to
        the widest window's track count."""
        pick = self.starts[rng.choice(len(self.starts), size=min(n, len(self.starts)),
                                      replace=False)]
        return self.windows_at(pick)

    def windows_at(self, pick: np.ndarray) -> tuple[list[Sequence], State]:
        """The windows starting at ``pick`` [M x 2] rows ``(sequence index, t0)``: as
        :meth:`sample`."""
        if self.states is None:
            raise RuntimeError("RolloutWindows.refresh must run before sample")
        wins = [_window(self.sequences[i], int(t0), self.K) for i, t0 in pick]
        N = max(max(w.N for w in wins), 1)
        cols = {}
        for f in fields(State):
            rows = []
            for i, t0 in pick:
                v = self.states[i][f.name][t0]
                if f.name == "last_obs":
                    v = v - int(t0)  # frame indices count from the window start
                if f.name not in _PER_SEQ and v.shape[0] < N:
                    pad = torch.full((N - v.shape[0],) + tuple(v.shape[1:]),
                                     _PAD.get(f.name, 0), dtype=v.dtype)
                    v = torch.cat([v, pad], 0)
                rows.append(v)
            cols[f.name] = torch.stack(rows, 0)
        return wins, State(**cols)


def roll_windows(model, windows: list[Sequence], start: State) -> tuple[Engine, list[State]]:
    """Roll ``model`` (with gradients, refine-off) over ``windows`` from ``start``: the engine
    and the states of frames 0..K (``start`` first)."""
    eng = Engine(model, windows)
    return eng, eng.roll(start)


def window_loss(model, windows: list[Sequence], start: State, yaw_weight: float = 5.0
                ) -> dict[str, torch.Tensor]:
    """Roll ``model`` (with gradients) over ``windows`` from ``start`` and score it against
    the truth, everything relative to the window's first camera (estimated / true):

    ``cam``: mean over windows and frames 1..K of ``|t_est - t_true| + yaw_weight |yaw error|``
    of the camera pose since the window start (m); ``ped``: mean distance (m) over frames 1..K
    of every pedestrian the estimator holds (observed or in its state) with a true position.
    """
    eng, hist = roll_windows(model, windows, start)
    gt_cam = torch.from_numpy(np.stack([w.gt_camera for w in windows])).to(DTYPE)  # B x T x 3
    gt_pos = np.full((eng.B, eng.T, eng.N, 2), np.nan)
    for b, w in enumerate(windows):
        gt_pos[b, :, :w.N] = w.gt_positions
    has_gt = torch.from_numpy(np.isfinite(gt_pos[..., 0]))
    gt_pos = torch.from_numpy(np.nan_to_num(gt_pos)).to(DTYPE)
    c0, g0 = start.cam, gt_cam[:, 0]
    w = torch.tensor([1.0, yaw_weight], dtype=DTYPE)  # metres, metres per radian
    cam_err, ped_err, ped_n = [], [], []
    for t, st in enumerate(hist[1:], start=1):
        d = geo.pose_between(c0, st.cam) - geo.pose_between(g0, gt_cam[:, t])
        err = torch.stack([d[:, :2].norm(dim=-1), geo.wrap_angle(d[:, 2]).abs()], -1)
        cam_err.append(err @ w)
        held = (st.has_state | eng.obs[:, t]) & has_gt[:, t]
        e = (geo.transform_to(c0[:, None], st.pos)
             - geo.transform_to(g0[:, None], gt_pos[:, t])).norm(dim=-1)
        ped_err.append((e * held).sum())
        ped_n.append(held.sum())
    cam = torch.stack(cam_err, 1).mean()
    ped = torch.stack(ped_err).sum() / torch.stack(ped_n).sum().clamp(min=1)
    return {"cam": cam, "ped": ped}


__all__ = ["RolloutWindows", "roll_windows", "window_loss"]
