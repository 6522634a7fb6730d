"""Simulated odometry readings from a sequence's true camera (``data build --odometry``).

FORMAT.md's optional ``odometry`` (T-1, 3) ``[dx, dy, dyaw]`` is the measured motion of camera t
in the frame of camera t-1; ``odometry_sigma`` (3,) is the per-step standard deviation a user
would state for it. Two kinds, each drawn per sequence with a seeded generator:

- ``wheel`` (a robot's wheel odometry): a scale error ``s ~ N(1, scale_std)`` and a yaw bias
  ``b ~ N(0, yaw_bias_std)`` rad per step, fixed for the sequence, as real wheel odometry
  drifts; per step the true motion ``g`` gives ``dx, dy = s g_xy + n`` with
  ``n ~ N(0, (noise_frac |g_xy| + noise_floor)^2)`` per axis and
  ``dyaw = g_yaw + b + N(0, yaw_noise^2)``;
- ``gyro`` (a phone's gyroscope): rotation only, ``dx, dy`` NaN, the same yaw noise and bias.

Every parameter and each sequence's drawn scale and bias are stored in the file
(``odometry_*`` keys). The stated sigma is what such a sensor's data sheet would give, the
per-step noise at a typical 0.45 m step with the bias folded in: it does not model the
persistence of the scale error or of the bias, as a user's stated sigma would not.
"""

from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass, replace

import numpy as np

from .. import geometry as geo
from ..errors import ConfigError
from ..sequence import Sequence

KINDS = ("none", "wheel", "gyro")
TYPICAL_STEP = 0.45  # m per 0.4 s step, a walking pace; for the stated sigma only


@dataclass(frozen=True)
class OdometryConfig:
    kind: str = "wheel"
    scale_std: float = 0.02  # per-sequence scale error of dx, dy
    noise_frac: float = 0.03  # per-step noise, share of the step length
    noise_floor: float = 0.005  # m, per-step noise floor
    yaw_noise: float = 0.01  # rad per step
    yaw_bias_std: float = 0.003  # rad per step, per-sequence bias

    def stated_sigma(self) -> np.ndarray:
        """(3,) the per-step sigma written as ``odometry_sigma``."""
        s_xy = float(np.hypot(self.noise_frac * TYPICAL_STEP + self.noise_floor,
                              self.scale_std * TYPICAL_STEP))
        s_yaw = float(np.hypot(self.yaw_noise, self.yaw_bias_std))
        if self.kind == "gyro":
            s_xy = 1.0  # no translation is read; any positive value (FORMAT.md)
        return np.array([s_xy, s_xy, s_yaw])


PARAMS = ("scale_std", "noise_frac", "noise_floor", "yaw_noise", "yaw_bias_std")


def parse_params(text: str | None, kind: str) -> OdometryConfig:
    """An :class:`OdometryConfig` of ``kind`` with the simulator's parameters overridden by
    ``text``, comma-separated ``NAME=VALUE`` pairs of :data:`PARAMS` (units as in the class:
    scale_std and noise_frac fractions, noise_floor m, yaw_noise and yaw_bias_std rad per
    step), e.g. ``"scale_std=0.04,yaw_bias_std=0.006"``; None or "" keeps every default.
    A malformed pair, an unknown name, a value not finite or below 0 is a one-line
    :class:`ConfigError` naming ``--odometry-params``."""
    cfg = OdometryConfig(kind=kind)
    if not text:
        return cfg
    kw: dict[str, float] = {}
    for pair in text.split(","):
        name, eq, value = pair.partition("=")
        name = name.strip()
        if not eq or name not in PARAMS:
            raise ConfigError(f"--odometry-params: '{pair.strip()}' is not NAME=VALUE with "
                              f"NAME one of {', '.join(PARAMS)}")
        try:
            x = float(value)
        except ValueError:
            raise ConfigError(f"--odometry-params: {name}='{value.strip()}' is not a "
                              "number") from None
        if not np.isfinite(x) or x < 0:
            raise ConfigError(f"--odometry-params: {name} must be finite and >= 0, got {x:g}")
        kw[name] = x
    cfg = replace(cfg, **kw)
    if not (cfg.stated_sigma() > 0).all():
        raise ConfigError("--odometry-params: every noise is 0, so the stated sigma would be 0 "
                          "(FORMAT.md needs odometry_sigma > 0)")
    return cfg


def simulate(gt_camera: np.ndarray, cfg: OdometryConfig, rng: np.random.Generator
             ) -> tuple[np.ndarray, dict[str, float]]:
    """Readings (T-1, 3) from true poses (T, 3) and the drawn ``{"scale", "yaw_bias"}``."""
    if cfg.kind not in ("wheel", "gyro"):
        raise ConfigError(f"--odometry must be one of {KINDS[1:]}, got '{cfg.kind}'")
    g = geo.pose_between(gt_camera[:-1], gt_camera[1:])
    scale = 1.0 + cfg.scale_std * rng.standard_normal() if cfg.kind == "wheel" else 1.0
    bias = cfg.yaw_bias_std * rng.standard_normal()
    step = np.linalg.norm(g[:, :2], axis=1)
    noise = (cfg.noise_frac * step + cfg.noise_floor)[:, None] * rng.standard_normal((len(g), 2))
    out = np.empty_like(g)
    out[:, :2] = scale * g[:, :2] + noise
    out[:, 2] = geo.wrap_angle(g[:, 2] + bias + cfg.yaw_noise * rng.standard_normal(len(g)))
    if cfg.kind == "gyro":
        out[:, :2] = np.nan
    return out, {"scale": float(scale), "yaw_bias": float(bias)}


def with_odometry(seq: Sequence, cfg: OdometryConfig, seed: int) -> Sequence:
    """``seq`` with simulated ``odometry`` / ``odometry_sigma`` and the ``odometry_*``
    parameters; seeded by ``seed`` and the sequence's scene, observer and first frame."""
    if seq.gt_camera is None:
        raise ConfigError("simulated odometry needs the true camera (gt_camera)")
    tag = f"{seq.scene}/{seq.observer_id}/{'' if seq.frame_ids is None else seq.frame_ids[0]}"
    rng = np.random.default_rng(np.random.SeedSequence(
        [int(seed) & 0xFFFFFFFF, zlib.crc32(b"odometry"), zlib.crc32(tag.encode())]))
    reading, drawn = simulate(seq.gt_camera, cfg, rng)
    extras = dict(seq.extras)
    for k, v in asdict(cfg).items():
        extras[f"odometry_{k}"] = np.array(v)
    extras["odometry_seed"] = np.array(int(seed))
    extras["odometry_drawn_scale"] = np.array(drawn["scale"])
    extras["odometry_drawn_yaw_bias"] = np.array(drawn["yaw_bias"])
    return replace(seq, odometry=reading, odometry_sigma=cfg.stated_sigma(), extras=extras)
