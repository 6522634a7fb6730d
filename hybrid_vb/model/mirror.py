"""Test-time mirror averaging: the network's prediction averaged with its prediction of the
mirrored frame (:class:`MirrorAveraged`).

Mirroring the image about the principal point's column (``u -> 2 c_x - u``) is, for a level
camera, mirroring the ground frame about its x axis (FORMAT.md: x forward, y left): every
``y`` and every yaw changes sign, and the mirrored world is as plausible a crowd as the real
one. The network was not trained to be symmetric, so its prediction of the mirrored frame,
mirrored back, is a second opinion whose errors are only partly those of the first; their
average is the prediction. Covariances are averaged (``(C1 + C2) / 2``); the calibration's
scales then fit the averaged predictions as they fit a plain network's.

The two opinions come from one pass of the network over a batch of twice the frames (the frames,
then their mirrors), not from two passes: the network's rows are independent, so the results are
the two passes' up to float rounding, and a frame costs one call's overhead instead of two
(``python -m hybrid_vb.bench``: the network step at 30 people).
"""

from __future__ import annotations

import torch

from .. import geometry as geo
from .features import FrameInputs

_S2 = (1.0, -1.0)  # the sign flip of a ground-frame [x, y]
_S3 = (1.0, -1.0, -1.0)  # of a pose or motion [x, y, yaw]
_VEC2 = ("pos", "vel", "foot", "pos_world", "vel_world")
_COV2 = ("pos_cov", "vel_cov")


def _flip(x: torch.Tensor, signs) -> torch.Tensor:
    return x * torch.tensor(signs, dtype=x.dtype)


def _flip_cov(c: torch.Tensor, signs) -> torch.Tensor:
    s = torch.tensor(signs, dtype=c.dtype)
    return c * (s[:, None] * s[None, :])


def mirror_inputs(inp: FrameInputs) -> FrameInputs:
    """The same frame seen in a mirror: boxes about the principal point's column, every
    world-frame y and yaw negated (intrinsics, heights, masks and stds unchanged)."""
    cx = inp.intrinsics[:, 0, 2][:, None]

    def boxes(b):
        return torch.stack([2 * cx - b[..., 2], b[..., 1], 2 * cx - b[..., 0], b[..., 3]], -1)

    kw = {f: getattr(inp, f) for f in inp.__dataclass_fields__}
    kw.update(boxes=boxes(inp.boxes), boxes_prev=boxes(inp.boxes_prev),
              state_pos=_flip(inp.state_pos, _S2), state_vel=_flip(inp.state_vel, _S2),
              prev_pose=_flip(inp.prev_pose, _S3), prev_ego=_flip(inp.prev_ego, _S3))
    return FrameInputs(**kw)


def mirror_outputs(out: dict) -> dict:
    """Outputs of a mirrored frame, mirrored back (``*_chol`` left out: recomputed)."""
    res = {}
    for k, v in out.items():
        if k == "ego":
            res[k] = _flip(v, _S3)
        elif k == "ego_cov":
            res[k] = _flip_cov(v, _S3)
        elif k in _VEC2:
            res[k] = _flip(v, _S2)
        elif k in _COV2:
            res[k] = _flip_cov(v, _S2)
        elif not k.endswith("_chol"):
            res[k] = v
    return res


class MirrorAveraged(torch.nn.Module):
    """``net`` (a ViewBirdiformer or a TransMotion) whose every prediction is the average of
    its prediction of the frame and of the mirrored frame (mirrored back). Same inputs and
    outputs as ``net``; inference only (the weights are ``net``'s)."""

    def __init__(self, net: torch.nn.Module):
        super().__init__()
        self.net = net
        self.cfg = net.cfg
        self.predicts_camera = getattr(net, "predicts_camera", True)

    def forward(self, inp: FrameInputs) -> dict:
        B = inp.obs.shape[0]
        m = mirror_inputs(inp)
        out = self.net(FrameInputs(**{f: torch.cat([getattr(inp, f), getattr(m, f)])
                                      for f in inp.__dataclass_fields__}))
        first = {k: v[:B] for k, v in out.items()}
        second = {k: v[B:] for k, v in out.items()}
        return average_outputs([first, mirror_outputs(second)])


def average_outputs(outs: list[dict]) -> dict:
    """The average of several predictions of one frame (same keys): floats averaged (masks
    such as ``active`` taken from the first), the ego yaw (where there is an ``ego``: a
    TransMotion predicts none) on the circle around the first's, covariances averaged
    (``mean C_k``) and the Cholesky factors remade from them."""
    a, k = outs[0], len(outs)
    out = {key: sum(o[key] for o in outs) / k if v.is_floating_point() else v
           for key, v in a.items() if not key.endswith("_chol")}
    if "ego" in a:
        yaw = a["ego"][..., 2]
        out["ego"][..., 2] = geo.wrap_angle(
            yaw + sum(geo.wrap_angle(o["ego"][..., 2] - yaw) for o in outs[1:]) / k)
    for key in [key for key in a if key.endswith("_chol")]:
        out[key] = torch.linalg.cholesky(out[key[:-len("_chol")] + "_cov"])
    return out
