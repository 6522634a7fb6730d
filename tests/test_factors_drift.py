"""Drift-aware learned priors: Jacobians against central differences at random non-zero-error
points, whitening, reduction to the drift-free factors at V = 0, and the drift's meaning."""

import math

import gtsam
import numpy as np
import pytest

from factors import make_ego_motion_factor, make_relative_position_factor, make_velocity_factor
from factors.drift import (
    ego_body_drift_error_with_jacobians,
    ego_drift_error_with_jacobians,
    make_ego_motion_body_drift_factor,
    make_ego_motion_drift_factor,
    make_relative_position_body_drift_factor,
    make_relative_position_drift_factor,
    make_velocity_body_drift_factor,
    make_velocity_drift_factor,
    relative_position_body_drift_error_with_jacobians,
    relative_position_drift_error_with_jacobians,
    velocity_body_drift_error_with_jacobians,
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


@pytest.mark.parametrize("scaled", [False, True])
def test_ego_drift_jacobians(scaled):
    rng = np.random.default_rng(301 + 10 * scaled)
    for _ in range(25):
        T1, T2 = rpose(rng), rpose(rng)
        V = rng.normal(0, 0.5, 2)
        k = float(rng.uniform(0.05, 3.0)) if scaled else 1.0
        delta = gtsam.Pose2(*rng.normal(0, 1, 3).tolist())
        e, (J1, J2, JV) = ego_drift_error_with_jacobians(delta, T1, T2, V, scale=k)
        assert np.linalg.norm(e) > 1e-3

        def f(a, b, v):
            return ego_drift_error_with_jacobians(delta, a, b, v, False, k)[0]

        close(J1, num_jac(lambda p: f(p, T2, V), T1, pose_retract, 3))
        close(J2, num_jac(lambda p: f(T1, p, V), T2, pose_retract, 3))
        close(JV, num_jac(lambda v: f(T1, T2, v), V, vec_retract, 2))


@pytest.mark.parametrize("scaled", [False, True])
def test_relative_and_velocity_drift_jacobians(scaled):
    rng = np.random.default_rng(302 + 10 * scaled)
    for _ in range(25):
        T = rpose(rng)
        P0, P1, V = rng.uniform(-8, 8, 2), rng.uniform(-8, 8, 2), rng.normal(0, 0.5, 2)
        p_rel, v_rel = rng.normal(0, 3, 2), rng.normal(0, 1, 2)
        k = float(rng.uniform(0.05, 3.0)) if scaled else 1.0

        def f(pose, p, v, jac=False):
            return relative_position_drift_error_with_jacobians(p_rel, pose, p, v, jac, k)

        e, J = f(T, P1, V, True)
        assert np.linalg.norm(e) > 1e-3
        close(J[0], num_jac(lambda p: f(p, P1, V)[0], T, pose_retract, 3))
        close(J[1], num_jac(lambda q: f(T, q, V)[0], P1, vec_retract, 2))
        close(J[2], num_jac(lambda v: f(T, P1, v)[0], V, vec_retract, 2))

        def g(pose, p0, p1, v, jac=False):
            return velocity_drift_error_with_jacobians(v_rel, pose, p0, p1, v, jac, k)

        e, J = g(T, P0, P1, V, True)
        assert np.linalg.norm(e) > 1e-3
        close(J[0], num_jac(lambda p: g(p, P0, P1, V)[0], T, pose_retract, 3))
        close(J[1], num_jac(lambda q: g(T, q, P1, V)[0], P0, vec_retract, 2))
        close(J[2], num_jac(lambda q: g(T, P0, q, V)[0], P1, vec_retract, 2))
        close(J[3], num_jac(lambda v: g(T, P0, P1, v)[0], V, vec_retract, 2))


def test_scaled_drift_is_the_drift_times_the_scale():
    """``scale k`` with V is the unscaled factor with k V; a negative or non-finite scale is
    refused."""
    rng = np.random.default_rng(305)
    T1, T2 = rpose(rng), rpose(rng)
    P0, P1, V = rng.uniform(-5, 5, 2), rng.uniform(-5, 5, 2), rng.normal(0, 0.5, 2)
    d, k = gtsam.Pose2(*rng.normal(0, 1, 3).tolist()), 2.5
    np.testing.assert_allclose(ego_drift_error_with_jacobians(d, T1, T2, V, False, k)[0],
                               ego_drift_error_with_jacobians(d, T1, T2, k * V, False)[0])
    f, g = relative_position_drift_error_with_jacobians, velocity_drift_error_with_jacobians
    np.testing.assert_allclose(f(P0, T1, P1, V, False, k)[0], f(P0, T1, P1, k * V, False)[0])
    np.testing.assert_allclose(g(P0, T1, P0, P1, V, False, k)[0],
                               g(P0, T1, P0, P1, k * V, False)[0])
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="scale"):
            make_ego_motion_drift_factor(1, 2, 3, np.zeros(3), np.eye(3), scale=bad)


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


@pytest.mark.parametrize("scaled", [False, True])
def test_body_drift_jacobians(scaled):
    """The camera-frame drift factors: Jacobians against central differences at random
    points where the error is not zero."""
    rng = np.random.default_rng(306 + 10 * scaled)
    for _ in range(25):
        T1, T2 = rpose(rng), rpose(rng)
        P0, P1, u = rng.uniform(-8, 8, 2), rng.uniform(-8, 8, 2), rng.normal(0, 0.5, 2)
        k = float(rng.uniform(0.05, 3.0)) if scaled else 1.0
        delta = gtsam.Pose2(*rng.normal(0, 1, 3).tolist())
        p_rel, v_rel = rng.normal(0, 3, 2), rng.normal(0, 1, 2)

        def f(a, b, v, jac=False):
            return ego_body_drift_error_with_jacobians(delta, a, b, v, jac, k)

        e, J = f(T1, T2, u, True)
        assert np.linalg.norm(e) > 1e-3
        close(J[0], num_jac(lambda p: f(p, T2, u)[0], T1, pose_retract, 3))
        close(J[1], num_jac(lambda p: f(T1, p, u)[0], T2, pose_retract, 3))
        close(J[2], num_jac(lambda v: f(T1, T2, v)[0], u, vec_retract, 2))

        def r(pose, p, v, jac=False):
            return relative_position_body_drift_error_with_jacobians(p_rel, pose, p, v, jac, k)

        e, J = r(T1, P1, u, True)
        assert np.linalg.norm(e) > 1e-3
        close(J[0], num_jac(lambda p: r(p, P1, u)[0], T1, pose_retract, 3))
        close(J[1], num_jac(lambda q: r(T1, q, u)[0], P1, vec_retract, 2))
        close(J[2], num_jac(lambda v: r(T1, P1, v)[0], u, vec_retract, 2))

        def g(pose, p0, p1, v, jac=False):
            return velocity_body_drift_error_with_jacobians(v_rel, pose, p0, p1, v, jac, k)

        e, J = g(T1, P0, P1, u, True)
        assert np.linalg.norm(e) > 1e-3
        close(J[0], num_jac(lambda p: g(p, P0, P1, u)[0], T1, pose_retract, 3))
        close(J[1], num_jac(lambda q: g(T1, q, P1, u)[0], P0, vec_retract, 2))
        close(J[2], num_jac(lambda q: g(T1, P0, q, u)[0], P1, vec_retract, 2))
        close(J[3], num_jac(lambda v: g(T1, P0, P1, v)[0], u, vec_retract, 2))


def test_body_drift_is_a_velocity_in_the_previous_camera():
    """Move camera 2 and the points of frame 2 by ``R1 w`` (w in camera 1's frame): with
    u = w each body-drift factor's error is the one before the move; at u = 0 the factors are
    the plain ones (checked through gtsam's factor error)."""
    rng = np.random.default_rng(307)
    T1, T2 = rpose(rng), rpose(rng)
    P0, P1 = rng.uniform(-5, 5, 2), rng.uniform(-5, 5, 2)
    w = np.array([0.3, -0.2])
    c, s = math.cos(T1.theta()), math.sin(T1.theta())
    Rw = np.array([[c, -s], [s, c]]) @ w
    T2s = gtsam.Pose2(T2.x() - Rw[0], T2.y() - Rw[1], T2.theta())
    delta = gtsam.Pose2(0.4, 0.1, 0.05)
    e0 = ego_body_drift_error_with_jacobians(delta, T1, T2, np.zeros(2), False)[0]
    np.testing.assert_allclose(
        e0, ego_body_drift_error_with_jacobians(delta, T1, T2s, w, False)[0], atol=1e-12)
    f = relative_position_body_drift_error_with_jacobians
    g = velocity_body_drift_error_with_jacobians
    np.testing.assert_allclose(f((1, 2), T1, P1, np.zeros(2), False)[0],
                               f((1, 2), T1, P1 - Rw, w, False)[0], atol=1e-12)
    np.testing.assert_allclose(g((1, 2), T1, P0, P1, np.zeros(2), False)[0],
                               g((1, 2), T1, P0, P1 - Rw, w, False)[0], atol=1e-12)
    X1, X2, K0, K1, U = (gtsam.symbol(ch, 0) for ch in "abcdu")
    vals = gtsam.Values()
    for key, val in ((X1, T1), (X2, T2)):
        vals.insert(key, val)
    for key, val in ((K0, P0), (K1, P1), (U, np.zeros(2))):
        vals.insert(key, val)
    C3, C2 = np.diag([0.1, 0.2, 0.05]), np.diag([0.3, 0.4])
    d = np.array([0.4, 0.1, 0.05])
    pairs = [(make_ego_motion_body_drift_factor(X1, X2, U, d, C3, 2.0),
              make_ego_motion_factor(X1, X2, d, C3)),
             (make_relative_position_body_drift_factor(X1, K1, U, d[:2], C2, 2.0),
              make_relative_position_factor(X1, K1, d[:2], C2)),
             (make_velocity_body_drift_factor(X1, K0, K1, U, d[:2], C2, 2.0),
              make_velocity_factor(X1, K0, K1, d[:2], C2))]
    for fd, fp in pairs:
        assert fd.error(vals) == pytest.approx(fp.error(vals), rel=1e-9)
