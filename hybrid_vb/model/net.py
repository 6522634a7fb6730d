"""ViewBirdiformer (paper, section IV), with learned covariances.

Encoder: the in-image states of the pedestrians observed at t -> MLP embedding -> one
multi-head self-attention layer + feed-forward. Decoder: one camera query (from the previous
ego-motion) and one query per track (its t - 1 position and velocity in the camera frame of
t - 1: the relative position transformation) -> self-attention -> cross-attention to the encoder
output -> feed-forward -> task heads: ego-motion ``[dx, dy, dyaw]`` and, per track, its position
and velocity at t in the camera frame of t - 1, each with a full covariance (Cholesky heads).

Departures from the paper, each a switch in :class:`ModelConfig`:

- each track's query also embeds that track's own box features (the tracker's ids say which
  box is whose; the paper leaves the pairing to attention);
- ``ego_hint``: a differentiable weighted least-squares ego-motion from the back-projected boxes
  and the t - 1 state (:func:`~hybrid_vb.model.features.ego_least_squares`) is an input of the
  camera query and the base its head corrects;
- ``residual_heads``: the position head corrects ``ego * foot`` (the box back-projected onto the
  ground and moved by the predicted ego-motion) for observed tracks and ``p + v`` for tracks
  only in the state; the velocity head corrects the previous velocity (without the relative
  transform, whose ``p`` and ``v`` are world coordinates, those two bases are 0 unless
  ``norel_zero_base`` is False: the shipped "w/o RelTransform" checkpoints);
- the inputs are normalised by the intrinsics and back-projected with the file's camera height
  (:func:`~hybrid_vb.model.features.image_features`), so one network serves any camera.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .. import geometry as geo
from .config import ModelConfig
from .features import (
    FrameInputs,
    as_dtype,
    ego_least_squares,
    finite_where_masked,
    image_features,
    relative_state,
)

ENC_IN = 10
CAM_IN = 15
PED_STATE_IN = 8
PED_HINT_IN = 4
EGO_SCALE = (0.5, 0.2, 0.1)  # m, m, rad per unit of the ego-motion head


def mlp(n_in: int, hidden: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.GELU(), nn.Linear(hidden, n_out))


def chol_from_params(raw: torch.Tensor, dim: int, scale: float) -> torch.Tensor:
    """Lower-triangular Cholesky factor ``[... x dim x dim]`` (dim 2 or 3) from
    ``raw [... x dim(dim+1)/2]``: ``dim`` log-diagonal entries (clamped), then the strictly
    lower entries row by row; everything times ``scale``."""
    d = torch.exp(raw[..., :dim].clamp(-8.0, 4.0)) * scale
    o = raw[..., dim:] * scale
    z = torch.zeros_like(d[..., 0])
    if dim == 2:
        rows = [[d[..., 0], z], [o[..., 0], d[..., 1]]]
    elif dim == 3:
        rows = [[d[..., 0], z, z], [o[..., 0], d[..., 1], z], [o[..., 1], o[..., 2], d[..., 2]]]
    else:
        raise ValueError(f"dim must be 2 or 3, got {dim}")
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


class Block(nn.Module):
    """Pre-norm attention + feed-forward (batch_first). ``memory=None`` -> self-attention."""

    def __init__(self, d: int, heads: int, ffn: int, dropout: float, cross: bool):
        super().__init__()
        self.ln_q = nn.LayerNorm(d)
        self.self_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.cross = cross
        if cross:
            self.ln_c = nn.LayerNorm(d)
            self.cross_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.ln_f = nn.LayerNorm(d)
        self.ffn = mlp(d, ffn, d)

    def forward(self, x, pad, memory=None, memory_pad=None):
        # an all-False mask is no mask: leave it out so attention takes its fast path
        if pad is not None and not bool(pad.any()):
            pad = None
        if memory_pad is not None and not bool(memory_pad.any()):
            memory_pad = None
        h = self.ln_q(x)
        x = x + self.self_attn(h, h, h, key_padding_mask=pad, need_weights=False)[0]
        if self.cross:
            h = self.ln_c(x)
            x = x + self.cross_attn(h, memory, memory, key_padding_mask=memory_pad,
                                    need_weights=False)[0]
        return x + self.ffn(self.ln_f(x))


class ViewBirdiformer(nn.Module):
    """``forward(inp: FrameInputs) -> dict`` of named outputs (see :meth:`forward`)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d, h = cfg.d_model, cfg.mlp_hidden
        self.enc_embed = mlp(ENC_IN, h, d)
        self.null_token = nn.Parameter(torch.zeros(1, 1, d))
        self.encoder = Block(d, cfg.n_heads, cfg.ffn_hidden, cfg.dropout, cross=False)
        self.cam_embed = mlp(CAM_IN, h, d)
        self.ped_state_embed = mlp(PED_STATE_IN + PED_HINT_IN, h, d)
        self.ped_obs_embed = mlp(ENC_IN, h, d)
        self.unobserved = nn.Parameter(torch.zeros(d))
        self.decoder = Block(d, cfg.n_heads, cfg.ffn_hidden, cfg.dropout, cross=True)
        self.ego_head = mlp(d, d, 3)
        self.ped_head = mlp(d, d, 2 + 2)
        # covariance heads read the decoder output (and the ego hint's variances) detached:
        # the likelihood loss shapes the variances only and never pulls the features, nor the
        # hint's noise parameters below, away from the means
        self.ego_cov_head = mlp(d + 3, d, 6)
        self.ped_cov_head = mlp(d + 4, d, 3 + 3)
        # learned noise of the least-squares ego hint (log std): per-point floor, per metre of
        # depth, missing velocity; prior std of the previous ego-motion
        self.hint_log_std = nn.Parameter(torch.tensor([math.log(0.1), math.log(0.03),
                                                       math.log(0.3)]))
        self.prior_log_std = nn.Parameter(torch.log(torch.tensor([0.15, 0.1, 0.05])))
        # absolute prior of an observer's ego-motion (learned: it walks forward along its
        # optical axis at a typical speed)
        self.first_prior_mean = nn.Parameter(torch.tensor([0.4, 0.0, 0.0]))
        self.first_prior_log_std = nn.Parameter(torch.log(torch.tensor([0.4, 0.2, 0.1])))
        nn.init.zeros_(self.ego_head[-1].weight)
        nn.init.zeros_(self.ego_head[-1].bias)
        nn.init.zeros_(self.ped_head[-1].weight)
        nn.init.zeros_(self.ped_head[-1].bias)
        for head in (self.ego_cov_head, self.ped_cov_head):
            nn.init.zeros_(head[-1].weight)
            nn.init.zeros_(head[-1].bias)

    # ------------------------------------------------------------------ pieces
    def encoder_tokens(self, inp: FrameInputs, cur: dict, prev: dict) -> torch.Tensor:
        """Per-slot in-image features [B x N x ENC_IN] (zero where unobserved)."""
        s = self.cfg.position_scale
        both = (inp.obs & inp.obs_prev)[..., None].to(cur["foot"].dtype)
        d_bear = (cur["bearing"] - prev["bearing"])[..., None] * both
        d_foot = (cur["foot"] - prev["foot"]) * both
        feats = torch.cat([cur["bearing"][..., None], d_bear * 10.0, cur["foot"] / s,
                           cur["tall"] / s, d_foot, both,
                           torch.log(cur["foot"][..., :1].clamp(min=0.3))], -1)
        return feats * inp.obs[..., None].to(feats.dtype)

    def ego_hint(self, inp, foot, p_rel, v_rel):
        B = foot.shape[0]
        hs = self.hint_log_std.exp()
        use = (inp.obs & inp.has_state).to(foot.dtype)
        m = p_rel + v_rel
        var = (hs[0] ** 2 + (hs[1] * foot[..., 0]) ** 2
               + hs[2] ** 2 * (1 - inp.has_vel.to(foot.dtype)) + inp.pos_std**2 + inp.vel_std**2)
        w = use / var
        # prior = N(previous ego-motion, cv^2 + its own std^2) x N(walk mean, walk^2): the first
        # carries the camera's motion on, the second is an absolute prior on how an observer
        # walks, which keeps the unobservable common velocity of camera and crowd from drifting
        known = inp.has_prev_ego[:, None].to(foot.dtype)
        p_cv = known / (self.prior_log_std.exp() ** 2 + inp.ego_std**2)
        p_walk = (1.0 / self.first_prior_log_std.exp() ** 2).expand(B, 3)
        prec = p_cv + p_walk
        mean = (p_cv * inp.prev_ego + p_walk * self.first_prior_mean) / prec
        d, cov = ego_least_squares(foot, m, w, mean, prec)
        return d, cov, use.sum(1)

    # ------------------------------------------------------------------ forward
    def forward(self, inp: FrameInputs) -> dict[str, torch.Tensor]:
        """Predict frame t from ``inp`` (float tensors of any floating dtype: cast to the
        parameters' dtype first; non-finite values behind a False mask read as 0, see
        :class:`FrameInputs`).

        Returns
        -------
        dict (float tensors in the parameters' dtype) with
            ``ego`` [B x 3]: ego-motion t - 1 -> t ``[dx, dy, dyaw]`` (m, m, rad), camera frame
            of t - 1; ``ego_cov`` [B x 3 x 3];
            ``pos`` [B x N x 2]: track positions at t in the camera frame of t - 1 (m);
            ``pos_cov`` [B x N x 2 x 2];
            ``vel`` [B x N x 2]: displacement t - 1 -> t in the camera frame of t - 1 (m per
            step); ``vel_cov`` [B x N x 2 x 2];
            ``active`` [B x N] bool: the slots predicted (others hold garbage);
            ``foot`` [B x N x 2]: the boxes back-projected at t (camera frame of t).
        """
        cfg = self.cfg
        s = cfg.position_scale
        inp = finite_where_masked(as_dtype(inp, self.null_token.dtype))
        B, N = inp.obs.shape
        cur = image_features(inp.boxes, inp.obs, inp.intrinsics, inp.camera_height,
                             inp.pedestrian_height)
        prev = image_features(inp.boxes_prev, inp.obs_prev, inp.intrinsics, inp.camera_height,
                              inp.pedestrian_height)
        enc_feats = self.encoder_tokens(inp, cur, prev)
        foot = cur["foot"]

        if cfg.rel_transform:
            p_in, v_in = relative_state(inp)
        else:  # ablation: the t - 1 state in world coordinates
            hs, hv = inp.has_state[..., None], (inp.has_vel & inp.has_state)[..., None]
            p_in = torch.where(hs, inp.state_pos, torch.zeros_like(inp.state_pos))
            v_in = torch.where(hv, inp.state_vel, torch.zeros_like(inp.state_vel))
        prev_ego = torch.where(inp.has_prev_ego[:, None], inp.prev_ego,
                               torch.zeros_like(inp.prev_ego))

        if cfg.ego_hint and cfg.rel_transform:
            hint, hint_cov, n_used = self.ego_hint(inp, foot, p_in, v_in)
        else:
            hint = prev_ego
            hint_cov = torch.diag_embed(torch.ones_like(prev_ego))
            n_used = (inp.obs & inp.has_state).sum(1).to(foot.dtype)
        ego_scale = hint.new_tensor(EGO_SCALE)

        # ---- encoder over the observed boxes (plus an always-present null token)
        tokens = self.enc_embed(enc_feats)
        if B == 1 or bool((inp.obs == inp.obs[:1]).all()):
            # rows sharing one mask (one frame online, or a frame and its mirror): keep only
            # the observed tokens, no padding (a padding mask would send the cross-attention
            # down torch's slower path, whose first call also costs a lazy import of 0.6 s)
            tokens = tokens[:, inp.obs[0]]
            memory_pad = None
        else:
            memory_pad = torch.cat([torch.zeros(B, 1, dtype=torch.bool), ~inp.obs], 1)
        memory = torch.cat([self.null_token.expand(B, 1, -1), tokens], 1)
        memory = self.encoder(memory, memory_pad)

        # ---- decoder queries
        hint_diag = torch.diagonal(hint_cov, dim1=-2, dim2=-1).clamp(min=1e-8)
        cam_feats = torch.cat([prev_ego / ego_scale, inp.has_prev_ego[:, None].to(foot.dtype),
                               hint / ego_scale, 0.1 * torch.log(hint_diag),
                               torch.log1p(n_used)[:, None],
                               torch.log1p(inp.obs.sum(1).to(foot.dtype))[:, None],
                               0.2 * torch.log(inp.ego_std + 0.005)], -1)
        q_cam = self.cam_embed(cam_feats)[:, None]
        moved = geo.transform_from(hint[:, None, :], foot)  # boxes moved into frame t - 1
        pred = p_in + v_in
        innov = (moved - pred) * (inp.obs & inp.has_state)[..., None].to(foot.dtype)
        ped_state = torch.cat([p_in / s, v_in, inp.has_state[..., None].to(foot.dtype),
                               (inp.has_vel & inp.has_state)[..., None].to(foot.dtype),
                               pred / s, innov.clamp(-5, 5),
                               0.2 * torch.log(inp.pos_std[..., None] + 0.01),
                               0.2 * torch.log(inp.vel_std[..., None] + 0.01)], -1)
        q_obs = torch.where(inp.obs[..., None], self.ped_obs_embed(enc_feats),
                            self.unobserved.expand(B, N, -1))
        q_ped = self.ped_state_embed(ped_state) + q_obs
        queries = torch.cat([q_cam, q_ped], 1)
        active = inp.active
        query_pad = torch.cat([torch.zeros(B, 1, dtype=torch.bool), ~active], 1)
        out = self.decoder(queries, query_pad, memory, memory_pad)

        # ---- heads
        e = self.ego_head(out[:, 0])
        base_ego = hint if cfg.residual_heads else torch.zeros_like(hint)
        ego = base_ego + e * ego_scale
        ego = torch.cat([ego[:, :2], geo.wrap_angle(ego[:, 2:])], -1)
        feat = out.detach()
        # the hint's variances detached too: they depend on hint_log_std, prior_log_std and
        # first_prior_*, which also set the ego mean (the camera query reads them attached)
        L_ego = chol_from_params(self.ego_cov_head(torch.cat(
            [feat[:, 0], 0.1 * torch.log(hint_diag).detach()], -1)), 3, 0.1)

        o = self.ped_head(out[:, 1:])
        oc = self.ped_cov_head(torch.cat([feat[:, 1:], inp.obs[..., None].to(foot.dtype),
                                          inp.has_state[..., None].to(foot.dtype),
                                          0.2 * torch.log(inp.pos_std[..., None] + 0.01),
                                          torch.log(foot[..., :1].clamp(min=0.3))], -1))
        if cfg.residual_heads:
            moved = geo.transform_from(ego[:, None, :], foot)
            hv = (inp.has_vel & inp.has_state)[..., None]
            if cfg.rel_transform or not cfg.norel_zero_base:
                state_pos, state_vel = pred, v_in
            else:  # p_in, v_in are world coordinates; the heads predict in the camera frame
                state_pos, state_vel = torch.zeros_like(pred), torch.zeros_like(v_in)
            base_pos = torch.where(inp.obs[..., None], moved, state_pos)
            base_vel = torch.where(hv, state_vel, torch.zeros_like(v_in))
        else:
            base_pos = torch.zeros_like(foot)
            base_vel = torch.zeros_like(foot)
        pos = base_pos + o[..., 0:2]
        vel = base_vel + o[..., 2:4] * 0.5
        L_pos = chol_from_params(oc[..., 0:3], 2, 0.3)
        L_vel = chol_from_params(oc[..., 3:6], 2, 0.3)
        eye2 = torch.eye(2, dtype=foot.dtype)
        return {
            "ego": ego,
            "ego_cov": L_ego @ L_ego.transpose(-1, -2) + 1e-8 * torch.eye(3, dtype=foot.dtype),
            "ego_chol": L_ego,
            "pos": pos,
            "pos_cov": L_pos @ L_pos.transpose(-1, -2) + 1e-8 * eye2,
            "pos_chol": L_pos,
            "vel": vel,
            "vel_cov": L_vel @ L_vel.transpose(-1, -2) + 1e-8 * eye2,
            "vel_chol": L_vel,
            "active": active,
            "foot": foot,
        }
