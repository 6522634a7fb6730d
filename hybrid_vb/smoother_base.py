"""What every part of the window smoother shares: the variable keys (``x_t`` camera poses,
``p`` track points with their ``SLOT`` layout, ``v_t`` drift velocities, ``w`` the common
drift, the odometry's ``b`` yaw bias) and their frame and dimension, the factor record of the
window, and :class:`SmootherFailure`. Import them from :mod:`hybrid_vb.smoother`."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam

SLOT = 1_000_000  # point keys: symbol('p', t * SLOT + track)


class SmootherFailure(RuntimeError):
    """The window could not be optimised (indeterminate system, non-finite values)."""


@dataclass
class _Factor:
    factor: object
    frames: tuple[int, ...]  # frames of its keys
    live: bool = True  # nonlinear (relinearised every iteration) or frozen / linear
    cv: tuple[int, int, int] | None = None  # a constant-velocity factor's three point keys


def xkey(t: int) -> int:
    return gtsam.symbol("x", t)


def vkey(t: int) -> int:
    return gtsam.symbol("v", t)


def pkey(t: int, n: int) -> int:
    return gtsam.symbol("p", t * SLOT + n)


def wkey() -> int:
    """The sequence's one common drift velocity (a Point2 of the batch's covariance graph,
    :attr:`hybrid_vb.smoother.WindowSmoother.common_drift`)."""
    return gtsam.symbol("w", 0)


def bkey() -> int:
    """The odometry's yaw bias (a 1-vector kept for the whole sequence)."""
    return gtsam.symbol("b", 0)


PERSISTENT = 1 << 40  # the "frame" of factors on persistent variables alone: never marginalised


def _frame_of(key: int) -> int:
    s = gtsam.Symbol(key)
    i = s.index()
    return int(i // SLOT) if chr(s.chr()) == "p" else int(i)


def _key_dim(key: int) -> int:
    return {"x": 3, "b": 1}.get(chr(gtsam.Symbol(key).chr()), 2)


def _is_pose_key(key: int) -> bool:
    return chr(gtsam.Symbol(key).chr()) == "x"
