"""TransMotion: the paper's on-ground-only motion baseline.

One multi-head self-attention layer over the tracks' t - 1 positions and velocities (world
frame, centred on the mean of the frame's tracks), predicting each track's position and
velocity at t. It never sees the ego-view, so it estimates no camera and cannot place a track
it has no state for.
"""

from __future__ import annotations

import torch
from torch import nn

from .config import ModelConfig
from .features import FrameInputs, as_dtype
from .net import Block, chol_from_params, mlp


class TransMotion(nn.Module):
    predicts_camera = False

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.embed = mlp(5, cfg.mlp_hidden, d)
        self.block = Block(d, cfg.n_heads, cfg.ffn_hidden, cfg.dropout, cross=False)
        self.head = mlp(d, d, 2 + 2)
        self.cov_head = mlp(d, d, 3 + 3)  # reads detached features (see ViewBirdiformer)
        for h in (self.head, self.cov_head):
            nn.init.zeros_(h[-1].weight)
            nn.init.zeros_(h[-1].bias)

    def forward(self, inp: FrameInputs) -> dict[str, torch.Tensor]:
        """Returns ``pos_world`` / ``vel_world`` [B x N x 2] (m, m per step, world frame) with
        ``pos_cov`` / ``vel_cov`` [B x N x 2 x 2] (world axes) and ``active`` [B x N] (the
        tracks with a t - 1 state); float inputs of any dtype are cast to the parameters'
        dtype first, and the outputs are in it."""
        s = self.cfg.position_scale
        inp = as_dtype(inp, self.head[0].weight.dtype)
        act = inp.has_state
        hv = (inp.has_vel & act)[..., None]
        p = torch.where(act[..., None], inp.state_pos, torch.zeros_like(inp.state_pos))
        v = torch.where(hv, inp.state_vel, torch.zeros_like(inp.state_vel))
        n = act.sum(1, keepdim=True).clamp(min=1).to(p.dtype)
        centre = p.sum(1, keepdim=True) / n[..., None]
        pc = torch.where(act[..., None], p - centre, torch.zeros_like(p))
        x = self.embed(torch.cat([pc / s, v, hv.to(p.dtype)], -1))
        # an all-empty frame would leave attention nothing to attend to: keep slot 0 open
        pad = ~act
        pad[:, 0] = pad[:, 0] & act.any(1)
        h = self.block(x, pad)
        o, oc = self.head(h), self.cov_head(h.detach())
        pos = p + v + o[..., 0:2]
        vel = v + 0.5 * o[..., 2:4]
        Lp, Lv = chol_from_params(oc[..., 0:3], 2, 0.3), chol_from_params(oc[..., 3:6], 2, 0.3)
        eye = 1e-8 * torch.eye(2, dtype=p.dtype)
        return {"pos_world": pos, "vel_world": vel, "pos_cov": Lp @ Lp.transpose(-1, -2) + eye,
                "pos_chol": Lp, "vel_cov": Lv @ Lv.transpose(-1, -2) + eye, "vel_chol": Lv,
                "active": act}
