"""Named losses (paper, eq. for L = L_traj + lambda1 L_ego + lambda2 L_proj) plus the Gaussian
negative log-likelihood that trains the covariance heads (on detached residuals, so it shapes
the variances without pulling the means)."""

from __future__ import annotations

import torch

from .. import geometry as geo
from .config import TrainConfig
from .features import image_features


def gaussian_nll(residual: torch.Tensor, chol: torch.Tensor) -> torch.Tensor:
    """``0.5 r^T Sigma^-1 r + log det L`` per entry, ``Sigma = L L^T``.

    r [... x D], L [... x D x D] lower triangular."""
    z = torch.linalg.solve_triangular(chol, residual[..., None], upper=False)[..., 0]
    logdet = torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
    return 0.5 * (z * z).sum(-1) + logdet


def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    m = mask.to(x.dtype)
    return (x * m).sum() / m.sum().clamp(min=1.0)


class Criterion:
    """``__call__(outputs, batch, step_fraction) -> dict`` of named losses and ``total``.

    ``batch`` holds the targets: ``ego_gt`` [B x 3]; ``pos_gt`` / ``vel_gt`` [B x N x 2] in the
    true camera frame of t - 1 with masks ``has_pos_gt`` / ``has_vel_gt`` [B x N];
    ``pos_world_gt`` / ``vel_world_gt`` (TransMotion); and the ``inputs`` (FrameInputs).
    """

    def __init__(self, cfg: TrainConfig, masked_mean=None):
        """``masked_mean(x, mask) -> scalar``: how every masked mean is taken (default: over
        this batch; distributed training passes one rank's share of the global batch's mean,
        :func:`hybrid_vb.train_steps.shard_masked_mean`)."""
        self.cfg = cfg
        self.kind = cfg.model.kind
        self.masked_mean = masked_mean or _masked_mean

    def weights(self, step_fraction: float) -> dict[str, float]:
        c = self.cfg
        lam_proj = c.lambda_proj if (c.reproj_loss and step_fraction >= c.proj_warmup) else 0.0
        w = {"traj": 1.0, "nll": c.lambda_nll}
        if self.kind == "viewbirdiformer":
            w.update(ego=c.lambda_ego, proj=lam_proj)
        return w

    def __call__(self, out: dict, batch: dict, step_fraction: float = 1.0) -> dict:
        losses = self._tm(out, batch) if self.kind == "transmotion" else self._vb(out, batch)
        w = self.weights(step_fraction)
        losses["total"] = sum(w[k] * losses[k] for k in w)
        return losses

    def _traj_nll(self, pos, vel, out, batch, pos_key, vel_key, only=None):
        mp, mv = batch["has_pos_gt"], batch["has_vel_gt"]
        if only is not None:
            mp, mv = mp & only, mv & only
        rp, rv = pos - batch[pos_key], vel - batch[vel_key]
        mean = self.masked_mean
        traj = mean(rp.norm(dim=-1), mp) + mean(rv.norm(dim=-1), mv)
        nll = (mean(gaussian_nll(rp.detach(), out["pos_chol"]), mp)
               + mean(gaussian_nll(rv.detach(), out["vel_chol"]), mv))
        return traj, nll

    def _vb(self, out, batch):
        traj, nll = self._traj_nll(out["pos"], out["vel"], out, batch, "pos_gt", "vel_gt")
        w = out["ego"].new_tensor([1.0, 1.0, self.cfg.ego_yaw_weight])
        de = out["ego"] - batch["ego_gt"]
        de = torch.cat([de[:, :2], geo.wrap_angle(de[:, 2:])], -1)
        ego = (de * w).norm(dim=-1).mean()
        nll = nll + gaussian_nll(de.detach(), out["ego_chol"]).mean()
        return {"traj": traj, "ego": ego, "proj": self._reprojection(out, batch), "nll": nll}

    def _reprojection(self, out, batch):
        """Predicted half-height point moved into the camera of t and projected, against the
        observed box centre, in normalised image units times the observed depth (so ~metres
        across the image, whatever the lens)."""
        inp = batch["inputs"]
        q = geo.transform_to(out["ego"][:, None, :], out["pos"])  # camera frame of t
        a = q[..., 0].clamp(min=0.3)
        half = 0.5 * inp.pedestrian_height[:, None]
        pred = torch.stack([-q[..., 1] / a, (inp.camera_height[:, None] - half) / a], -1)
        f = image_features(inp.boxes, inp.obs, inp.intrinsics, inp.camera_height,
                           inp.pedestrian_height)
        obs_xy = torch.stack([f["bearing"], f["elev"]], -1)
        err = (pred - obs_xy).norm(dim=-1) * f["foot"][..., 0].detach()
        return self.masked_mean(err, inp.obs)

    def _tm(self, out, batch):
        traj, nll = self._traj_nll(out["pos_world"], out["vel_world"], out, batch,
                                   "pos_world_gt", "vel_world_gt", only=out["active"])
        return {"traj": traj, "nll": nll}
