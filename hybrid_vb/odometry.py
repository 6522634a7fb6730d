"""Estimator-side odometry helpers (FORMAT.md ``odometry``, ``odometry_sigma``).

:func:`dead_reckoning` integrates the readings alone (the "odometry alone" baseline);
:func:`place_on` moves an estimate's pedestrians onto another camera trajectory, keeping their
positions relative to the camera (the baseline's pedestrians: the network's, seen from the
dead-reckoned camera).
"""

from __future__ import annotations

import numpy as np

from . import geometry as geo


def dead_reckoning(odometry: np.ndarray) -> np.ndarray:
    """Camera poses (T, 3) in the first camera's frame from readings (T-1, 3); a step without
    a full reading repeats the last full one (a missing first one: no motion). All NaN when no
    step has a translation (a gyroscope alone cannot dead-reckon a position)."""
    odo = np.asarray(odometry, dtype=np.float64)
    T = odo.shape[0] + 1
    cam = np.zeros((T, 3))
    full = np.isfinite(odo).all(1)
    if not full.any():
        return np.full((T, 3), np.nan)
    last = np.zeros(3)
    for t in range(1, T):
        if full[t - 1]:
            last = odo[t - 1]
        cam[t] = geo.pose_compose(cam[t - 1], last)
    return cam


def place_on(camera_from: np.ndarray, positions: np.ndarray, camera_to: np.ndarray
             ) -> np.ndarray:
    """Positions (T, N, 2) estimated with cameras ``camera_from`` (T, 3), moved so that their
    positions relative to the camera are the same under ``camera_to`` (T, 3)."""
    rel = geo.transform_to(camera_from[:, None, :], positions)
    return geo.transform_from(camera_to[:, None, :], rel)


def has_full_reading(odometry: np.ndarray | None) -> bool:
    """Readings (K-1, 3) hold at least one full ``[dx, dy, dyaw]`` step: the smoother then
    leans on them for scale (:meth:`~hybrid_vb.smoother.SmootherConfig.with_full_odometry`)."""
    return odometry is not None and bool(np.isfinite(odometry).all(1).any())
