"""In-image pedestrian states ``s = [p_x, p_y, dp_x, dp_y]`` (the paper's encoder input).

``p`` is the box centre (pixels) and ``dp`` its motion since the previous frame (pixels per
frame step). Optionally each track is first smoothed, causally, by a constant-velocity Kalman
filter on the box centre (filterpy), as SORT-style trackers do; then ``dp`` is the filter's
velocity estimate. Normalisation by the intrinsics happens in the model's feature code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import box_centre


@dataclass(frozen=True)
class KalmanConfig:
    centre_std_px: float = 0.75  # measurement noise of a box centre (1 px edges -> ~0.71 px)
    accel_std_px: float = 4.0  # white-noise acceleration, px per step^2
    init_vel_std_px: float = 20.0  # prior on the velocity of a new track, px per step
    max_gap: int = 2  # a track unseen for more frames restarts its filter


def image_states(boxes: np.ndarray, smooth: bool = False,
                 kalman: KalmanConfig | None = None) -> np.ndarray:
    """Image states of every track.

    Parameters
    ----------
    boxes : ndarray (T, N, 4)
        ``[u_min, v_min, u_max, v_max]`` pixels, NaN where unobserved.
    smooth : bool
        Filter each track's centre with a causal constant-velocity Kalman filter.

    Returns
    -------
    ndarray (T, N, 4)
        ``[p_x, p_y, dp_x, dp_y]`` in pixels and pixels per step; all NaN where the box is
        unobserved; ``dp`` is NaN where the track was not observed at t - 1 (raw mode) or
        where its filter just (re)started (smooth mode).
    """
    boxes = np.asarray(boxes, dtype=np.float64)
    c = box_centre(boxes)
    out = np.full(boxes.shape[:2] + (4,), np.nan)
    if not smooth:
        out[..., :2] = c
        out[1:, :, 2:] = c[1:] - c[:-1]
        out[0, :, 2:] = np.nan
        out[~np.isfinite(c[..., 0])] = np.nan
        return out
    cfg = kalman or KalmanConfig()
    for n in range(boxes.shape[1]):
        out[:, n] = _filter_track(c[:, n], cfg)
    return out


def _filter_track(c: np.ndarray, cfg: KalmanConfig) -> np.ndarray:
    from filterpy.common import Q_discrete_white_noise
    from filterpy.kalman import KalmanFilter

    T = c.shape[0]
    out = np.full((T, 4), np.nan)
    kf = None
    last_seen = -10**9
    for t in range(T):
        obs = np.isfinite(c[t, 0])
        if kf is not None:
            if t - last_seen > cfg.max_gap:
                kf = None
            else:
                kf.predict()
        if not obs:
            continue
        if kf is None:
            kf = KalmanFilter(dim_x=4, dim_z=2)  # state [u, du, v, dv]
            kf.F = np.array([[1, 1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]], float)
            kf.H = np.array([[1, 0, 0, 0], [0, 0, 1, 0]], float)
            kf.R = np.eye(2) * cfg.centre_std_px**2
            q = Q_discrete_white_noise(dim=2, dt=1.0, var=cfg.accel_std_px**2)
            kf.Q = np.kron(np.eye(2), q)
            kf.x = np.array([c[t, 0], 0.0, c[t, 1], 0.0])
            kf.P = np.diag([cfg.centre_std_px**2, cfg.init_vel_std_px**2] * 2)
            out[t] = [c[t, 0], c[t, 1], np.nan, np.nan]
        else:
            kf.update(c[t])
            x = kf.x
            out[t] = [x[0], x[2], x[1], x[3]]
        last_seen = t
    return out
