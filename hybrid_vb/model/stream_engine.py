"""The network one frame at a time, for a live sequence whose tracks are not known ahead.

:class:`StreamEngine` is :class:`~hybrid_vb.model.rollout.Engine` (same ``predict`` and
``update``, so the same math) over one sequence (B = 1) whose boxes arrive frame by frame
(:meth:`StreamEngine.set_frame`) and whose track slots grow as new tracks appear
(:meth:`StreamEngine.grow`, :func:`grow_state`). Two things make its results independent of
how many slots exist and of the order in which tracks appeared:

- only active slots go through the network (``Engine.predict`` with B = 1: padding
  invariance), in ascending order of each slot's *key* (the caller's track id), so that the
  network reads the tracks in the same order whatever slot each got;
- a new slot starts with exactly the values an unobserved slot of ``Engine.initial_state``
  holds (:meth:`StreamEngine.blank`), and an inactive slot's values never change, so a track
  first seen at frame t meets the state it would have met in a padded batch.

Only the boxes of frames t and t - 1 are kept: memory does not grow with the stream.
"""

from __future__ import annotations

import numpy as np
import torch

from .dataset import DTYPE
from .features import image_features
from .rollout import Engine, State, cov_std, foot_cov

_TRACK_STATE = ("pos", "pos_cov", "vel", "has_state", "has_vel", "last_obs", "pos_std",
                "vel_std")


class StreamEngine(Engine):
    """:class:`Engine` for one live sequence (B = 1): ``set_frame`` each frame's boxes, then
    ``initial_state`` (frame 0) or ``predict`` / ``update`` as the batched engine."""

    def __init__(self, model, intrinsics, camera_height: float, pedestrian_height: float):
        self.model = model
        self.keep = model.cfg.keep_frames
        self.K = torch.from_numpy(np.asarray(intrinsics, dtype=np.float64)[None]).to(DTYPE)
        self.cam_h = torch.tensor([camera_height], dtype=DTYPE)
        self.ped_h = torch.tensor([pedestrian_height], dtype=DTYPE)
        self.B, self.N = 1, 0
        self.keys = torch.zeros(0, dtype=torch.int64)  # [N] the ordering key of each slot
        self._frames: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}

    # ------------------------------------------------------------------ frames and slots
    def grow(self, keys: list[int]) -> int:
        """Add one slot per key (in order); returns the first new slot's index."""
        first = self.N
        k = len(keys)
        if not k:
            return first
        self.keys = torch.cat([self.keys, torch.as_tensor(keys, dtype=torch.int64)])
        self.N += k
        for t, (b, o) in list(self._frames.items()):
            self._frames[t] = (torch.cat([b, torch.ones(1, k, 4, dtype=DTYPE)], 1),
                               torch.cat([o, torch.zeros(1, k, dtype=torch.bool)], 1))
        return first

    def keep_slots(self, keep: torch.Tensor) -> None:
        """Only the slots ``keep`` [k] (int64, in that order) remain (the others retired:
        :mod:`hybrid_vb.slot_retire`); the kept frames' boxes follow."""
        self.keys = self.keys[keep]
        self.N = int(keep.numel())
        for t, (b, o) in list(self._frames.items()):
            self._frames[t] = (b[:, keep], o[:, keep])

    def set_frame(self, t: int, boxes: dict[int, np.ndarray]) -> None:
        """Frame t's boxes: slot -> ``[u_min, v_min, u_max, v_max]`` (pixels, finite). Keeps
        frames t and t - 1 only."""
        arr = np.full((self.N, 4), np.nan)
        for n, b in boxes.items():
            arr[n] = b
        obs = torch.from_numpy(np.isfinite(arr[:, 0]))[None]
        self._frames[t] = (torch.from_numpy(np.nan_to_num(arr, nan=1.0)).to(DTYPE)[None], obs)
        for old in [f for f in self._frames if f < t - 1]:
            del self._frames[old]

    def frame(self, t: int) -> tuple[torch.Tensor, torch.Tensor]:
        return self._frames[t]

    def token_order(self, active: torch.Tensor) -> torch.Tensor:
        """Active slots in ascending order of their keys (stable)."""
        idx = torch.nonzero(active).flatten()
        return idx[torch.argsort(self.keys[idx], stable=True)]

    # ------------------------------------------------------------------ state growth
    def blank(self, k: int) -> dict[str, torch.Tensor]:
        """Per-track state fields [1 x k x ...] of k slots never observed: what
        ``Engine.initial_state`` gives an unobserved slot, computed by the same code."""
        boxes = torch.ones(1, k, 4, dtype=DTYPE)
        obs = torch.zeros(1, k, dtype=torch.bool)
        f = image_features(boxes, obs, self.K, self.cam_h, self.ped_h)
        cov = foot_cov(f["foot"], f["bearing"], self.K[:, None, 0, 0], self.K[:, None, 1, 1],
                       self.cam_h[:, None])
        return {"pos": f["foot"], "pos_cov": cov, "vel": torch.zeros(1, k, 2, dtype=DTYPE),
                "has_state": obs.clone(), "has_vel": torch.zeros(1, k, dtype=torch.bool),
                "last_obs": torch.where(obs, 0, -(10**6)).long(), "pos_std": cov_std(cov),
                "vel_std": torch.full((1, k), 0.5, dtype=DTYPE)}


def grow_state(state: State, blank: dict[str, torch.Tensor]) -> State:
    """``state`` with the slots of ``blank`` (:meth:`StreamEngine.blank`) appended."""
    kw = {name: getattr(state, name) for name in state.__dataclass_fields__}
    for name in _TRACK_STATE:
        kw[name] = torch.cat([kw[name], blank[name].to(kw[name].dtype)], 1)
    return State(**kw)
