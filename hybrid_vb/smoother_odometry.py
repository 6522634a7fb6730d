"""The smoother's config for a sequence with odometry (FORMAT.md ``odometry``): the
``odometry_*`` fields of :class:`~hybrid_vb.smoother_config.SmootherConfig` applied
(:func:`with_full_odometry`), and the odometry's drift ramps scaled with the sensor's stated
sigma (:func:`odometry_ramp_ratio`, :func:`with_odometry_ramps`, ``smooth --odometry-ramps``).
``SmootherConfig`` exposes each as a method of the same name."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from .errors import ConfigError

if TYPE_CHECKING:
    from .smoother_config import SmootherConfig

#: the stated odometry_sigma [m, rad] per 0.4 s step at which the odometry's drift ramps
#: (odometry_drift_sigma, odometry_yaw_drift_sigma, gyro_yaw_drift_sigma) were chosen: the
#: default simulated wheel's (data/odometry.py, ``OdometryConfig().stated_sigma()[[0, 2]]``)
ODOMETRY_RAMP_REF = (0.020573040611440982, 0.01044030650891055)
#: the choices of ``smooth --odometry-ramps`` (:func:`with_odometry_ramps`)
ODOMETRY_RAMPS = ("fixed", "yaw", "scaled")


def with_full_odometry(cfg: SmootherConfig) -> SmootherConfig:
    """The config for a sequence with full odometry readings: ``cfg`` with its ``odometry_*``
    fields applied (the network's ego-motion factor given no weight unless
    ``odometry_network_ego``, its relative-position factors widened by ``odometry_rel_mult``
    and held against the previous camera, the batch's passes and the drift ramp the
    odometry's own, the batch's seen tracks read out as the online window's without odometry,
    the window's reads scaled by ``odometry_rel_seen_scale`` / ``odometry_rel_unseen_scale``
    where set)."""
    kw = {"rel_scale": cfg.rel_scale * cfg.odometry_rel_mult,
          "velocity_prior": cfg.velocity_prior and cfg.odometry_velocity_prior,
          "rel_anchor": cfg.odometry_rel_anchor}
    if cfg.odometry_accel_sigma is not None:
        kw["accel_sigma"] = cfg.odometry_accel_sigma
    if cfg.odometry_batch_stationary is not None:
        kw["batch_stationary"] = tuple(cfg.odometry_batch_stationary)
    if cfg.odometry_batch_accel_huber is not None:
        kw["batch_accel_huber"] = tuple(cfg.odometry_batch_accel_huber)
    # the batch's read-out of the seen tracks: the online one's without odometry (val, wheel:
    # in95 0.953 without the batch's own seen scale and range term, 0.967 with those chosen
    # without); the window's reads: odometry_rel_seen_scale / odometry_rel_unseen_scale
    kw["batch_rel_seen_scale"] = kw["batch_rel_range_px"] = None
    if cfg.odometry_rel_seen_scale is not None:
        kw["rel_seen_scale"] = cfg.odometry_rel_seen_scale
        kw["batch_rel_seen_scale"] = cfg.rel_seen_scale
    kw["rel_unseen_scale"] = (1.0 if cfg.odometry_rel_unseen_scale is None
                              else cfg.odometry_rel_unseen_scale)
    if not cfg.odometry_network_ego:
        kw["ego_scale"] = (1e8, 1e8, 1e8)  # the network's ego-motion factor: no weight
    if cfg.drift_mode in ("covariance", "network"):  # the odometry's ramp: per step
        kw["drift_sigma"], kw["drift_mode"] = cfg.odometry_drift_sigma, "covariance"
    return replace(cfg, **kw)


def odometry_ramp_ratio(cfg: SmootherConfig, sigma) -> tuple[float, float]:
    """``(position, yaw)`` factors on the odometry's drift ramps for a reading of stated
    ``sigma`` (3,) ``[m, m, rad]`` per step. With ``r_xy = sigma[0] / ref[0]`` and
    ``r_yaw = sigma[2] / ref[1]`` (``ref`` = ``cfg.odometry_ramp_ref``; a ratio whose sigma
    is not finite and positive counts 1), the yaw's factor is ``r_yaw`` and the position's
    ``sqrt((r_xy^2 + r_yaw^2) / 2)``: a camera's position drifts by its translation errors
    and by its heading's, in about equal parts on the wheel the ramps were chosen on (val,
    scripts/ramp_probe.py); 1 with ``cfg.odometry_ramp_position`` False. (1, 1) without a
    reference."""
    if cfg.odometry_ramp_ref is None or sigma is None:
        return 1.0, 1.0
    s = np.asarray(sigma, dtype=np.float64).reshape(-1)
    r = []
    for x, ref in ((s[0], cfg.odometry_ramp_ref[0]), (s[-1], cfg.odometry_ramp_ref[1])):
        ok = np.isfinite(x) and x > 0 and np.isfinite(ref) and ref > 0
        r.append(float(x) / float(ref) if ok else 1.0)
    if not cfg.odometry_ramp_position:
        return 1.0, r[1]
    pos = r[0] if r[0] == r[1] else float(np.sqrt(0.5 * (r[0] ** 2 + r[1] ** 2)))
    return pos, r[1]


def with_odometry_ramps(cfg: SmootherConfig, choice: str) -> SmootherConfig:
    """``smooth --odometry-ramps``: "fixed" = the ramps as set (``odometry_ramp_ref`` None),
    "scaled" = scaled by each sequence's stated sigma over :data:`ODOMETRY_RAMP_REF`, "yaw" =
    only the yaw's ramp scaled. Another choice is a one-line :class:`ConfigError`."""
    if choice not in ODOMETRY_RAMPS:
        raise ConfigError(f"--odometry-ramps must be one of {', '.join(ODOMETRY_RAMPS)}, "
                          f"got {choice!r}")
    return replace(cfg, odometry_ramp_ref=None if choice == "fixed" else ODOMETRY_RAMP_REF,
                   odometry_ramp_position=choice != "yaw")


def with_position_ramp_of(cfg: SmootherConfig, sigma) -> SmootherConfig:
    """``cfg`` (already :func:`with_full_odometry`) with the odometry's position ramp
    (``drift_sigma``, ``odometry_drift_sigma`` per step) scaled by the position factor of
    :func:`odometry_ramp_ratio` for a reading of stated ``sigma`` (3,); ``cfg`` itself where
    that factor is 1 (no ``odometry_ramp_ref``, or the sigma it was chosen at)."""
    r = odometry_ramp_ratio(cfg, sigma)[0]
    if r == 1.0:
        return cfg
    return replace(cfg, drift_sigma=float(cfg.odometry_drift_sigma) * r)
