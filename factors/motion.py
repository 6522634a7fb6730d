"""Constant-velocity motion prior on three consecutive positions of one pedestrian.

The error ``p2 - 2 p1 + p0`` (metres, world frame) is linear in the ``Point2`` variables, so
the production factor is a C++ ``LinearContainerFactor`` around a ``JacobianFactor``
linearised at zero: exact, and no Python callback runs during optimisation. A CustomFactor
with the same error is kept as a reference for tests.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

__all__ = [
    "constant_velocity_error",
    "constant_velocity_factor_error",
    "make_constant_velocity_custom_factor",
    "make_constant_velocity_factor",
]

_I2 = np.eye(2)
_M2I2 = -2.0 * np.eye(2)


def _sigma_noise(sigma_m: float) -> gtsam.noiseModel.Base:
    if not (math.isfinite(sigma_m) and sigma_m > 0.0):
        raise ValueError(f"sigma_m must be positive, got {sigma_m!r}")
    return gtsam.noiseModel.Isotropic.Sigma(2, float(sigma_m))


def constant_velocity_error(p0, p1, p2) -> np.ndarray:
    """Second difference of three consecutive positions.

    Parameters
    ----------
    p0, p1, p2 : array_like, shape (2,)
        World positions at frames t-1, t, t+1, metres.

    Returns
    -------
    np.ndarray, shape (2,)
        ``p2 - 2 p1 + p0``, metres, world frame.
    """
    return (
        np.asarray(p2, dtype=np.float64)
        - 2.0 * np.asarray(p1, dtype=np.float64)
        + np.asarray(p0, dtype=np.float64)
    )


def constant_velocity_factor_error(this, values, H) -> np.ndarray:
    """CustomFactor callback on keys ``(p0, p1, p2)``, all ``Point2``.

    Returns ``p2 - 2 p1 + p0``, shape (2,), metres, world frame; fills ``H`` with the
    constant (2, 2) blocks ``I, -2 I, I`` when ``H`` is not None.
    """
    k0, k1, k2 = this.keys()
    e = values.atPoint2(k2) - 2.0 * values.atPoint2(k1) + values.atPoint2(k0)
    if H is not None:
        H[0] = _I2
        H[1] = _M2I2
        H[2] = _I2
    return e


def make_constant_velocity_custom_factor(
    k0: int, k1: int, k2: int, sigma_m: float
) -> gtsam.CustomFactor:
    """Python-callback version of :func:`make_constant_velocity_factor` (for tests).

    Parameters
    ----------
    k0, k1, k2 : int
        Keys of the ``Point2`` positions at three consecutive frames.
    sigma_m : float
        Standard deviation of the second difference, metres.

    Returns
    -------
    gtsam.CustomFactor
    """
    return gtsam.CustomFactor(_sigma_noise(sigma_m), [k0, k1, k2], constant_velocity_factor_error)


def make_constant_velocity_factor(
    k0: int, k1: int, k2: int, sigma_m: float
) -> gtsam.LinearContainerFactor:
    """Constant-velocity prior ``p2 - 2 p1 + p0 ~ N(0, sigma_m^2 I)`` in C++.

    Parameters
    ----------
    k0, k1, k2 : int
        Keys of the ``Point2`` positions at three consecutive frames.
    sigma_m : float
        Standard deviation of the second difference, metres (world frame).

    Returns
    -------
    gtsam.LinearContainerFactor
        A ``JacobianFactor(k0, I, k1, -2I, k2, I, 0, Isotropic(sigma_m))`` linearised at zero
        ``Values``; exact because ``Point2`` is a vector space.
    """
    noise = _sigma_noise(sigma_m)
    zero = gtsam.Values()
    for k in (k0, k1, k2):
        zero.insert(k, np.zeros(2))
    jf = gtsam.JacobianFactor(k0, _I2, k1, _M2I2, k2, _I2, np.zeros(2), noise)
    return gtsam.LinearContainerFactor(jf, zero)
