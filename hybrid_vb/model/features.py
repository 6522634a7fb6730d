"""Network inputs for one frame t, camera-independent by construction (torch, batched).

A :class:`FrameInputs` holds what an online estimator knows at frame t: the boxes of t and
t - 1, the camera (intrinsics, height, assumed pedestrian height), and its own state of t - 1
(camera pose, pedestrian positions and velocities, previous ego-motion) in its world frame.

:func:`image_features` turns boxes into quantities that do not depend on the lens or the image
size: bearing tangents ``(u - cx) / fx`` and ground positions back-projected in metres (from the
box bottom with the camera height, and from the box height with the assumed pedestrian height).
The raw row coordinate, which would tie the network to one camera height, is not an input.
:func:`relative_state` is the paper's relative position transformation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import torch

from .. import geometry as geo

MAX_DEPTH = 50.0  # m; back-projections are clamped here (far or degenerate boxes)
MIN_DEPTH = 0.3  # m


@dataclass
class FrameInputs:
    """Inputs of one frame for a batch of B frames with N track slots each.

    Boxes are pixels ``[u_min, v_min, u_max, v_max]`` (any value where the mask is False);
    positions are metres in the estimator's world frame; velocities are metres per frame step.

    boxes, boxes_prev : [B x N x 4] boxes at t and at t - 1
    obs, obs_prev : [B x N] bool, a box exists at t / at t - 1
    intrinsics : [B x 3 x 3]; camera_height, pedestrian_height : [B] metres
    state_pos : [B x N x 2] track positions at t - 1, world frame
    state_vel : [B x N x 2] displacement t - 2 -> t - 1, world frame
    has_state, has_vel : [B x N] bool
    prev_pose : [B x 3] camera pose at t - 1 ``[x, y, yaw]``, world frame
    prev_ego : [B x 3] ego-motion t - 2 -> t - 1 (camera frame of t - 2)
    has_prev_ego : [B] bool
    pos_std, vel_std : [B x N] the estimator's own standard deviation (m, m per step) of each
        track's t - 1 position / velocity relative to its camera; 0 for a ground-truth state
    ego_std : [B x 3] standard deviation of ``prev_ego`` (0 for ground truth)

    Where its mask is False a field may hold anything, NaN and inf included (padding, a
    caller's fill): ``boxes`` / ``boxes_prev`` where ``obs`` / ``obs_prev``, ``state_pos``,
    ``pos_std`` and ``vel_std`` where ``has_state``, ``state_vel`` where ``has_vel &
    has_state``, ``prev_ego`` and ``ego_std`` where ``has_prev_ego`` is False. The
    ViewBirdiformer reads a non-finite value there as 0 (:func:`finite_where_masked`) and a
    finite one as it is (the std inputs of a track without a state and ``ego_std`` of a frame
    without a previous ego-motion still reach its outputs); TransMotion reads only
    ``state_pos`` / ``state_vel``, and only where their masks are True.

    The float tensors may be of any floating dtype: the networks cast them to their
    parameters' dtype (float32 for every shipped checkpoint; :func:`as_dtype`) and their
    outputs are in that dtype.
    """

    boxes: torch.Tensor
    obs: torch.Tensor
    boxes_prev: torch.Tensor
    obs_prev: torch.Tensor
    intrinsics: torch.Tensor
    camera_height: torch.Tensor
    pedestrian_height: torch.Tensor
    state_pos: torch.Tensor
    state_vel: torch.Tensor
    has_state: torch.Tensor
    has_vel: torch.Tensor
    prev_pose: torch.Tensor
    prev_ego: torch.Tensor
    has_prev_ego: torch.Tensor
    pos_std: torch.Tensor
    vel_std: torch.Tensor
    ego_std: torch.Tensor

    @property
    def active(self) -> torch.Tensor:
        """[B x N] bool: the slot is a track the network predicts (observed or in the state)."""
        return self.obs | self.has_state

    def map(self, fn) -> FrameInputs:
        return FrameInputs(**{f.name: fn(getattr(self, f.name)) for f in fields(self)})

    def index(self, idx) -> FrameInputs:
        return self.map(lambda x: x[idx])


def as_dtype(inp: FrameInputs, dtype: torch.dtype) -> FrameInputs:
    """``inp`` with its float tensors cast to ``dtype`` (masks untouched; ``inp`` itself when
    they already are ``dtype``): float64 inputs to a float32 network, say."""
    if all(not x.is_floating_point() or x.dtype == dtype
           for x in (getattr(inp, f.name) for f in fields(inp))):
        return inp
    return inp.map(lambda x: x.to(dtype) if x.is_floating_point() else x)


def _masks(inp: FrameInputs) -> dict[str, torch.Tensor]:
    """Each masked float field of ``inp`` -> where its values mean something (FrameInputs)."""
    return {"boxes": inp.obs, "boxes_prev": inp.obs_prev, "state_pos": inp.has_state,
            "state_vel": inp.has_vel & inp.has_state, "pos_std": inp.has_state,
            "vel_std": inp.has_state, "prev_ego": inp.has_prev_ego, "ego_std": inp.has_prev_ego}


def finite_where_masked(inp: FrameInputs) -> FrameInputs:
    """``inp`` with every non-finite value where its field's mask is False (FrameInputs) set to
    0, so that NaN or inf behind a False mask cannot reach a real output through a ``0 * x``;
    every other value is kept bitwise (``inp`` itself when nothing needs replacing)."""
    xs = {name: getattr(inp, name) for name in ("boxes", "boxes_prev", "state_pos",
                                                 "state_vel", "pos_std", "vel_std",
                                                 "prev_ego", "ego_std")}
    # the usual case, every value finite, with one read-back (a GPU waits once): a NaN or an
    # inf anywhere makes the sum of the sums non-finite (an overflow only takes the long way)
    if math.isfinite(float(torch.stack([x.detach().sum() for x in xs.values()]).sum())):
        return inp
    masks = _masks(inp)
    kw = {}
    for name, x in xs.items():
        m = masks[name]
        m = m.reshape(m.shape + (1,) * (x.dim() - m.dim()))
        bad = ~(m | torch.isfinite(x))
        if bool(bad.any()):
            kw[name] = torch.where(bad, torch.zeros_like(x), x)
    return replace(inp, **kw) if kw else inp


def image_features(boxes: torch.Tensor, obs: torch.Tensor, intrinsics: torch.Tensor,
                   camera_height: torch.Tensor, pedestrian_height: torch.Tensor) -> dict:
    """Camera-independent features of boxes ``[B x N x 4]`` (pixels).

    Returns a dict of tensors:
    ``bearing`` [B x N] = (u_c - cx) / fx; ``elev`` [B x N] = (v_c - cy) / fy;
    ``foot`` [B x N x 2] ground position (m, camera ground frame) back-projected from the box
    bottom with the camera height; ``tall`` [B x N x 2] the same from the box height with the
    assumed pedestrian height. Unobserved slots are zero.
    """
    K = intrinsics[:, None]  # [B x 1 x 3 x 3]
    fx, fy, cx, cy = K[..., 0, 0], K[..., 1, 1], K[..., 0, 2], K[..., 1, 2]
    b = torch.where(obs[..., None], boxes, torch.ones_like(boxes))
    uc = 0.5 * (b[..., 0] + b[..., 2])
    bearing = (uc - cx) / fx
    elev = (0.5 * (b[..., 1] + b[..., 3]) - cy) / fy
    bottom = (b[..., 3] - cy) / fy  # = camera_height / depth for the feet
    height = (b[..., 3] - b[..., 1]) / fy  # = pedestrian height / depth
    ch, ph = camera_height[:, None], pedestrian_height[:, None]
    a_foot = (ch / bottom.clamp(min=ch / MAX_DEPTH)).clamp(MIN_DEPTH, MAX_DEPTH)
    a_tall = (ph / height.clamp(min=ph / MAX_DEPTH)).clamp(MIN_DEPTH, MAX_DEPTH)
    foot = torch.stack([a_foot, -bearing * a_foot], -1)
    tall = torch.stack([a_tall, -bearing * a_tall], -1)
    z = obs.to(boxes.dtype)
    return {"bearing": bearing * z, "elev": elev * z, "foot": foot * z[..., None],
            "tall": tall * z[..., None]}


def relative_state(inp: FrameInputs) -> tuple[torch.Tensor, torch.Tensor]:
    """The paper's relative position transformation: the state of t - 1 in the camera ground
    frame of t - 1. Returns ``(p_rel [B x N x 2], v_rel [B x N x 2])``, zero where absent."""
    pose = inp.prev_pose[:, None, :]
    p = geo.transform_to(pose, inp.state_pos)
    R = geo.rot2(inp.prev_pose[:, 2])  # [B x 2 x 2]
    v = torch.einsum("bji,bnj->bni", R, inp.state_vel)  # R^T v
    hs, hv = inp.has_state[..., None], (inp.has_vel & inp.has_state)[..., None]
    return torch.where(hs, p, torch.zeros_like(p)), torch.where(hv, v, torch.zeros_like(v))


def ego_least_squares(q: torch.Tensor, m: torch.Tensor, w: torch.Tensor,
                      prior_mean: torch.Tensor, prior_prec: torch.Tensor, iters: int = 2):
    """Weighted least-squares ego-motion ``d = [dx, dy, dyaw]`` with ``d * q_i ~ m_i``.

    ``q`` [B x N x 2]: positions in the camera frame of t (from the boxes); ``m`` [B x N x 2]:
    the same pedestrians predicted in the camera frame of t - 1; ``w`` [B x N] weights (0 for
    unused slots), 1/m^2; Gaussian prior ``prior_mean`` [B x 3] with diagonal precision
    ``prior_prec`` [B x 3]. Gauss-Newton from the prior mean, differentiable.
    Returns ``(d [B x 3], cov [B x 3 x 3])``.
    """
    x = prior_mean
    H = None
    for _ in range(iters):
        c, s = torch.cos(x[:, 2])[:, None], torch.sin(x[:, 2])[:, None]
        rq = torch.stack([c * q[..., 0] - s * q[..., 1], s * q[..., 0] + c * q[..., 1]], -1)
        r = rq + x[:, None, :2] - m  # [B x N x 2]
        d = torch.stack([-rq[..., 1], rq[..., 0]], -1)  # d(rq)/d yaw
        sw = w.sum(1)
        swd = (w[..., None] * d).sum(1)
        swdd = (w * (d * d).sum(-1)).sum(1)
        zero = torch.zeros_like(sw)
        H = torch.stack([
            torch.stack([sw, zero, swd[:, 0]], -1),
            torch.stack([zero, sw, swd[:, 1]], -1),
            torch.stack([swd[:, 0], swd[:, 1], swdd], -1),
        ], -2) + torch.diag_embed(prior_prec)
        g = torch.stack([(w * r[..., 0]).sum(1), (w * r[..., 1]).sum(1),
                         (w * (d * r).sum(-1)).sum(1)], -1) + prior_prec * (x - prior_mean)
        x = x - torch.linalg.solve(H, g[..., None])[..., 0]
    return x, torch.linalg.inv(H)
