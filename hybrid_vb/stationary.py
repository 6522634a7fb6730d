"""The batch's stationary pass: standing pedestrians held still, as landmarks.

A standing person is a point fixed on the ground: held still, it tells the camera's motion the
way a landmark does, including what a wheel's yaw bias and per-step noise hide
(scripts/odometry_bound.py: an oracle that knows who stands takes the camera's error to about
0.74x dead reckoning's on val). Who stands is read from the batch's own solution over a window
of frames, not from one step (a tight per-step standing mode holds slow walkers still:
docs/RESULTS.md, session 19): for each track's step ``(t, t + 1)`` between two nodes, a straight
line is fitted to the track's estimated positions at its box frames within ``w`` frames of the
step (at least three); a step whose line is slower than ``speed`` (m per step) gets a
zero-velocity factor ``p(t + 1) - p(t) = 0`` of std ``sigma`` (m per step, gtsam's
``BetweenFactorPoint2``), and the graph is solved again
(``SmootherConfig.batch_stationary = (w, speed, sigma)``).
"""

from __future__ import annotations

import gtsam
import numpy as np

from .smoother_base import pkey

__all__ = ["hold_still", "stationary_steps", "window_speed"]


def window_speed(frames: np.ndarray, positions: np.ndarray) -> float:
    """Speed (m per step) of the least-squares straight line through ``positions`` (K, 2)
    at ``frames`` (K,); needs K >= 3 distinct frames."""
    f = np.asarray(frames, dtype=np.float64)
    f = f - f.mean()
    slope = f @ np.asarray(positions, dtype=np.float64) / (f @ f)  # (2,), the mean drops out
    return float(np.linalg.norm(slope))


def stationary_steps(sm, w: int, speed: float) -> list[tuple[int, int]]:
    """``[(t, n), ...]``: the steps ``(t, t + 1)`` of track ``n`` (nodes at both frames) whose
    window line (module docstring) is slower than ``speed``, at ``sm``'s current values."""
    out = []
    for n, seen in sm.box_frames().items():
        seen = np.asarray(seen)
        pos = np.array([sm.values.atPoint2(pkey(int(t), n)) for t in seen])
        for t in range(int(seen[0]), int(seen[-1])):
            if not (sm.has_node(t, n) and sm.has_node(t + 1, n)):
                continue
            near = (seen >= t - w) & (seen <= t + 1 + w)
            if near.sum() >= 3 and window_speed(seen[near], pos[near]) < speed:
                out.append((t, n))
    return out


def hold_still(sm, steps: list[tuple[int, int]], sigma: float) -> None:
    """Add a zero-velocity factor of std ``sigma`` (m per step) on each step of ``steps``."""
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"batch_stationary's sigma must be positive, got {sigma!r}")
    nm = gtsam.noiseModel.Isotropic.Sigma(2, float(sigma))
    for t, n in steps:
        sm._add(gtsam.BetweenFactorPoint2(pkey(t, n), pkey(t + 1, n), np.zeros(2), nm),
                (t, t + 1), live=False)
