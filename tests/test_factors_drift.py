"""Drift-aware learned priors: Jacobians against central differences at random non-zero-error
points, whitening, reduction to the drift-free factors at V = 0, and the drift's meaning."""

import math

import gtsam
import numpy as np
import pytest

from factors import make_ego_motion_factor, make_relative_position_factor, make_velocity_factor
from factors.drift import (
    ego_drift_error_with_jacobians,
    make_ego_motion_drift_factor,
    make_relative_position_drift_factor,
    make_velocity_drift_factor,
    relative_position_drift_error_with_jacobians,
    velocity_drift_error_with_jacobians,
)

EPS = 1e-6


def rpose(rng):
    return gtsam.Pose2(*rng.uniform(-5, 5, 2).tolist(), float(rng.uniform(-math.pi, math.pi)))


def num_jac(f, x, retract, dim):
    """Central differences of f (returns vector) w.r.t. x through ``retract(x, delta)``."""
    cols = []
    for i in range(dim):
        d = np.zeros(dim)
        d[i] = EPS
        cols.append((f(retract(x, d)) - f(retract(x, -d))) / (2 * EPS))
    return np.column_stack(cols)


def pose_retract(p, d):
    return p.retract(d)


def vec_retract(v, d):
    return v + d


def close(J, Jn):
    np.testing.assert_allclose(J, Jn, rtol=0, atol=1e-6 * max(1.0, np.abs(Jn).max()))


def test_ego_drift_jacobians():
    rng = np.random.default_rng(301)
    for _ in range(25):
        T1, T2 = rpose(rng), rpose(rng)
        V = rng.normal(0, 0.5, 2)
        delta = gtsam.Pose2(*rng.normal(0, 1, 3).tolist())
        e, (J1, J2, JV) = ego_drift_error_with_jacobians(delta, T1, T2, V)
        assert np.linalg.norm(e) > 1e-3
        close(J1, num_jac(lambda p: ego_drift_error_with_jacobians(delta, p, T2, V, False)[0],
                          T1, pose_retract, 3))
        close(J2, num_jac(lambda p: ego_drift_error_with_jacobians(delta, T1, p, V, False)[0],
                          T2, pose_retract, 3))
        close(JV, num_jac(lambda v: ego_drift_error_with_jacobians(delta, T1, T2, v, False)[0],
                          V, vec_retract, 2))


def test_relative_and_velocity_drift_jacobians():
    rng = np.random.default_rng(302)
    for _ in range(25):
        T = rpose(rng)
        P0, P1, V = rng.uniform(-8, 8, 2), rng.uniform(-8, 8, 2), rng.normal(0, 0.5, 2)
        p_rel, v_rel = rng.normal(0, 3, 2), rng.normal(0, 1, 2)
        e, J = relative_position_drift_error_with_jacobians(p_rel, T, P1, V)
        assert np.linalg.norm(e) > 1e-3
        f = relative_position_drift_error_with_jacobians
        close(J[0], num_jac(lambda p: f(p_rel, p, P1, V, False)[0], T, pose_retract, 3))
        close(J[1], num_jac(lambda q: f(p_rel, T, q, V, False)[0], P1, vec_retract, 2))
        close(J[2], num_jac(lambda v: f(p_rel, T, P1, v, False)[0], V, vec_retract, 2))
        g = velocity_drift_error_with_jacobians
        e, J = g(v_rel, T, P0, P1, V)
        assert np.linalg.norm(e) > 1e-3
        close(J[0], num_jac(lambda p: g(v_rel, p, P0, P1, V, False)[0], T, pose_retract, 3))
        close(J[1], num_jac(lambda q: g(v_rel, T, q, P1, V, False)[0], P0, vec_retract, 2))
        close(J[2], num_jac(lambda q: g(v_rel, T, P0, q, V, False)[0], P1, vec_retract, 2))
        close(J[3], num_jac(lambda v: g(v_rel, T, P0, P1, v, False)[0], V, vec_retract, 2))


def test_drift_factors_reduce_to_plain_ones_at_zero_drift_and_whiten():
    rng = np.random.default_rng(303)
    X1, X2, P0, P1, V = (gtsam.symbol(c, 0) for c in "abcdv")
    T1, T2 = rpose(rng), rpose(rng)
    vals = gtsam.Values()
    vals.insert(X1, T1)
    vals.insert(X2, T2)
    vals.insert(P0, rng.uniform(-5, 5, 2))
    vals.insert(P1, rng.uniform(-5, 5, 2))
    vals.insert(V, np.zeros(2))
    A = rng.normal(0, 0.3, (3, 3))
    C3 = A @ A.T + 0.1 * np.eye(3)
    C2 = C3[:2, :2]
    d = rng.normal(0, 1, 3)
    pairs = [
        (make_ego_motion_drift_factor(X1, X2, V, d, C3), make_ego_motion_factor(X1, X2, d, C3)),
        (make_relative_position_drift_factor(X1, P1, V, d[:2], C2),
         make_relative_position_factor(X1, P1, d[:2], C2)),
        (make_velocity_drift_factor(X1, P0, P1, V, d[:2], C2),
         make_velocity_factor(X1, P0, P1, d[:2], C2)),
    ]
    for fd, f in pairs:
        assert fd.error(vals) == pytest.approx(f.error(vals), rel=1e-9)
        Ad, bd = fd.linearize(vals).jacobian()
        Ap, bp = f.linearize(vals).jacobian()
        np.testing.assert_allclose(bd, bp, atol=1e-9)
        np.testing.assert_allclose(Ad[:, :Ap.shape[1]], Ap, atol=1e-9)


def test_common_velocity_is_absorbed_by_the_drift():
    """Shift the camera and every point of frame 2 by one velocity w: with V = w every drift
    factor's error is the same as before the shift; without, it changes."""
    rng = np.random.default_rng(304)
    T1, T2 = rpose(rng), rpose(rng)
    P0, P1 = rng.uniform(-5, 5, 2), rng.uniform(-5, 5, 2)
    w = np.array([0.3, -0.2])
    T2s = gtsam.Pose2(T2.x() - w[0], T2.y() - w[1], T2.theta())
    delta = gtsam.Pose2(0.4, 0.1, 0.05)
    e0 = ego_drift_error_with_jacobians(delta, T1, T2, np.zeros(2), False)[0]
    e1 = ego_drift_error_with_jacobians(delta, T1, T2s, w, False)[0]
    np.testing.assert_allclose(e0, e1, atol=1e-12)
    r0 = relative_position_drift_error_with_jacobians((1, 2), T1, P1, np.zeros(2), False)[0]
    r1 = relative_position_drift_error_with_jacobians((1, 2), T1, P1 - w, w, False)[0]
    np.testing.assert_allclose(r0, r1, atol=1e-12)
    v0 = velocity_drift_error_with_jacobians((1, 2), T1, P0, P1, np.zeros(2), False)[0]
    v1 = velocity_drift_error_with_jacobians((1, 2), T1, P0, P1 - w, w, False)[0]
    np.testing.assert_allclose(v0, v1, atol=1e-12)
