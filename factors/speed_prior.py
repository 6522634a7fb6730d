"""Absolute-motion prior: how fast people walk, as a max-mixture factor on one agent's step.

Boxes show motion relative to the camera only; one velocity added to the camera and to every
pedestrian changes no box (the common velocity). What pins it is that people do not move
arbitrarily: on the training scenes' ground truth a step of 0.4 s is either *standing*
(|v| about 0, a 2-D Gaussian of std ``sigma_stand`` per axis) or *walking* (a ring: |v| about
``mu_walk`` with std ``sigma_walk``, any direction). The factor holds one agent's step
``v = p1 - p0`` (a pedestrian's two consecutive positions, or the camera carrier's two
consecutive poses, world frame, metres per step) under whichever mode explains it best at the
current estimate (max-mixture, Olson & Agarwal 2012: the mode is re-chosen at every
linearisation, so the estimate cannot be pulled through the gap between the modes):

- standing: ``e = v / sigma_stand`` (2,);
- walking: ``e = [(|v| - mu_walk) / sigma_walk, 0]`` (2,).

The mode minimises ``0.5 |e|^2 - log(w) + log(normaliser)``, with the ring's normaliser
``2 pi |v| sigma sqrt(2 pi)``. Errors are whitened (unit noise model); Jacobians analytic.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import gtsam
import numpy as np

__all__ = ["SpeedPrior", "make_camera_speed_factor", "make_point_speed_factor", "mode_costs",
           "speed_error"]


@dataclass(frozen=True)
class SpeedPrior:
    """The two modes (metres per step) and the standing share ``w_stand``."""

    w_stand: float = 0.14
    sigma_stand: float = 0.03
    mu_walk: float = 0.44
    sigma_walk: float = 0.19

    def __post_init__(self):
        if not (0 < self.w_stand < 1 and self.sigma_stand > 0 and self.sigma_walk > 0
                and self.mu_walk > 0):
            raise ValueError(f"bad speed prior {self}")


def mode_costs(v: np.ndarray, prior: SpeedPrior) -> tuple[float, float]:
    """Negative log-likelihood of a step ``v`` (2,) metres per step under the standing and
    the walking mode (``inf`` for walking at ``|v|`` = 0): ``0.5 |e|^2`` plus the mode's
    ``-log(weight) + log(normaliser)``."""
    rho = float(math.hypot(v[0], v[1]))
    stand = np.asarray(v, dtype=np.float64) / prior.sigma_stand
    cost_s = 0.5 * float(stand @ stand) - math.log(prior.w_stand) \
        + math.log(2 * math.pi * prior.sigma_stand**2)
    if rho <= 1e-9:
        return cost_s, math.inf
    z = (rho - prior.mu_walk) / prior.sigma_walk
    return cost_s, 0.5 * z * z - math.log(1 - prior.w_stand) \
        + math.log(2 * math.pi * rho * prior.sigma_walk * math.sqrt(2 * math.pi))


def speed_error(v: np.ndarray, prior: SpeedPrior) -> tuple[np.ndarray, np.ndarray, str]:
    """Whitened error (2,), its Jacobian d e / d v (2, 2) and the chosen mode for a step
    ``v`` (2,) metres per step."""
    rho = float(math.hypot(v[0], v[1]))
    stand = v / prior.sigma_stand
    cost_s, cost_w = mode_costs(v, prior)
    if rho > 1e-9:
        z = (rho - prior.mu_walk) / prior.sigma_walk
        if cost_w < cost_s:
            J = np.zeros((2, 2))
            J[0] = v / (rho * prior.sigma_walk)
            return np.array([z, 0.0]), J, "walk"
    return stand, np.eye(2) / prior.sigma_stand, "stand"


def _point_speed(prior: SpeedPrior, this, values, H):
    k = this.keys()
    v = values.atPoint2(k[1]) - values.atPoint2(k[0])
    e, J, _ = speed_error(v, prior)
    if H is not None:
        H[0], H[1] = -J, J.copy()
    return e


def make_point_speed_factor(k0: int, k1: int, prior: SpeedPrior) -> gtsam.CustomFactor:
    """Speed prior on the step between two ``Point2`` keys (a track at t - 1 and t)."""
    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2), [k0, k1],
                              functools.partial(_point_speed, prior))


def _camera_speed(prior: SpeedPrior, this, values, H):
    k = this.keys()
    T0, T1 = values.atPose2(k[0]), values.atPose2(k[1])
    if H is None:
        d = T0.between(T1)
        return speed_error(np.array([d.x(), d.y()]), prior)[0]
    A0, A1 = np.zeros((3, 3), order="F"), np.zeros((3, 3), order="F")
    d = T0.between(T1, A0, A1)
    e, J, _ = speed_error(np.array([d.x(), d.y()]), prior)
    # d's translation moves by R(d) [dx, dy] for a tangent step [dx, dy, dtheta] of d
    c, s = math.cos(d.theta()), math.sin(d.theta())
    JR = J @ np.array([[c, -s], [s, c]])
    H[0], H[1] = JR @ A0[:2], JR @ A1[:2]
    return e


def make_camera_speed_factor(k0: int, k1: int, prior: SpeedPrior) -> gtsam.CustomFactor:
    """Speed prior on the camera carrier's step between two ``Pose2`` keys (the norm of the
    translation of ``between(T0, T1)``, the same in either frame)."""
    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2), [k0, k1],
                              functools.partial(_camera_speed, prior))
