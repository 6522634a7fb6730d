"""Tests of factors.learned_prior: ego-motion, relative position, velocity, gaussian_noise."""

import math

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X
from gtsam.utils import numerical_derivative as nd

from factors import (
    gaussian_noise,
    make_ego_motion_factor,
    make_relative_position_factor,
    make_velocity_factor,
)
from factors.learned_prior import (
    relative_position_error,
    relative_position_error_with_jacobians,
    velocity_error,
    velocity_error_with_jacobians,
)


def random_pose(rng) -> gtsam.Pose2:
    return gtsam.Pose2(*rng.uniform(-5, 5, 2).tolist(), float(rng.uniform(-math.pi, math.pi)))


def random_cov(rng, d: int) -> np.ndarray:
    A = rng.normal(0.0, 0.3, (d, d))
    return A @ A.T + 0.05 * np.eye(d)


def rot(theta: float) -> np.ndarray:
    return np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])


def assert_jac_close(J, Jn):
    scale = max(1.0, float(np.max(np.abs(Jn))))
    np.testing.assert_allclose(J, Jn, rtol=0, atol=1e-7 * scale)


def assert_whitened(factor, values, e, Js, cov):
    """linearize() == sqrt-information times the raw error and Jacobians."""
    R = gtsam.noiseModel.Gaussian.Covariance(cov).R()
    A, b = factor.linearize(values).jacobian()
    np.testing.assert_allclose(A, R @ np.hstack(Js), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(b, -R @ e, rtol=1e-10, atol=1e-10)
    assert factor.error(values) == pytest.approx(0.5 * e @ np.linalg.solve(cov, e), rel=1e-10)


# ---------------------------------------------------------------- relative position


def test_relative_position_matches_transform_to_and_numerical():
    rng = np.random.default_rng(201)
    for _ in range(25):
        pose = random_pose(rng)
        point = rng.uniform(-10, 10, 2)
        p_rel = pose.transformTo(point) + rng.normal(0.0, 1.0, 2)
        e, (Jt, Jp) = relative_position_error_with_jacobians(tuple(p_rel), pose, point)
        assert np.linalg.norm(e) > 0.05
        Dt = np.zeros((2, 3), order="F")
        Dp = np.zeros((2, 2), order="F")
        np.testing.assert_allclose(e, pose.transformTo(point, Dt, Dp) - p_rel, atol=1e-12)
        np.testing.assert_allclose(Jt, Dt, atol=1e-12)
        np.testing.assert_allclose(Jp, Dp, atol=1e-12)

        def h(T, p, p_rel=tuple(p_rel)):
            return relative_position_error_with_jacobians(p_rel, T, p, False)[0]

        assert_jac_close(Jt, nd.numericalDerivative21(h, pose, point))
        assert_jac_close(Jp, nd.numericalDerivative22(h, pose, point))


def test_relative_position_factor_callback_and_linearization():
    rng = np.random.default_rng(202)
    for _ in range(10):
        pose, point = random_pose(rng), rng.uniform(-10, 10, 2)
        p_rel, cov = rng.normal(0, 5, 2), random_cov(rng, 2)
        f = make_relative_position_factor(X(0), L(0), p_rel, cov)
        v = gtsam.Values()
        v.insert(X(0), pose)
        v.insert(L(0), point)
        e, J = relative_position_error_with_jacobians(tuple(p_rel), pose, point)
        H = gtsam.JacobianVector()
        H.append(np.zeros((2, 3)))
        H.append(np.zeros((2, 2)))
        np.testing.assert_array_equal(relative_position_error(tuple(p_rel), f, v, H), e)
        np.testing.assert_array_equal(H[0], J[0])
        np.testing.assert_array_equal(H[1], J[1])
        np.testing.assert_array_equal(relative_position_error(tuple(p_rel), f, v, None), e)
        assert_whitened(f, v, e, J, cov)


# ---------------------------------------------------------------- velocity


def test_velocity_matches_numpy_and_numerical():
    rng = np.random.default_rng(203)
    for _ in range(25):
        pose = random_pose(rng)
        p0, p1 = rng.uniform(-10, 10, 2), rng.uniform(-10, 10, 2)
        v_rel = tuple(rng.normal(0.0, 1.0, 2))
        e, (Jt, J0, J1) = velocity_error_with_jacobians(v_rel, pose, p0, p1)
        np.testing.assert_allclose(e, rot(pose.theta()).T @ (p1 - p0) - v_rel, atol=1e-12)
        assert np.linalg.norm(e) > 0.05

        def h(T, a, b, v_rel=v_rel):
            return velocity_error_with_jacobians(v_rel, T, a, b, False)[0]

        Jtn = nd.numericalDerivative31(h, pose, p0, p1)
        assert_jac_close(Jt, Jtn)
        np.testing.assert_array_equal(Jt[:, :2], 0.0)
        assert_jac_close(J0, nd.numericalDerivative32(h, pose, p0, p1))
        assert_jac_close(J1, nd.numericalDerivative33(h, pose, p0, p1))


def test_velocity_factor_callback_and_linearization():
    rng = np.random.default_rng(204)
    for _ in range(10):
        pose = random_pose(rng)
        p0, p1 = rng.uniform(-10, 10, 2), rng.uniform(-10, 10, 2)
        v_rel, cov = rng.normal(0, 1, 2), random_cov(rng, 2)
        f = make_velocity_factor(X(0), L(0), L(1), v_rel, cov)
        v = gtsam.Values()
        v.insert(X(0), pose)
        v.insert(L(0), p0)
        v.insert(L(1), p1)
        e, J = velocity_error_with_jacobians(tuple(v_rel), pose, p0, p1)
        H = gtsam.JacobianVector()
        for shape in ((2, 3), (2, 2), (2, 2)):
            H.append(np.zeros(shape))
        np.testing.assert_array_equal(velocity_error(tuple(v_rel), f, v, H), e)
        for i in range(3):
            np.testing.assert_array_equal(H[i], J[i])
        assert_whitened(f, v, e, J, cov)


# ---------------------------------------------------------------- ego-motion


def test_ego_motion_zero_at_between_and_numerical_jacobians():
    rng = np.random.default_rng(205)
    for _ in range(20):
        T_prev, T_cur = random_pose(rng), random_pose(rng)
        cov = random_cov(rng, 3)
        d = T_prev.between(T_cur)
        f = make_ego_motion_factor(X(0), X(1), [d.x(), d.y(), d.theta()], cov)
        assert isinstance(f, gtsam.BetweenFactorPose2)
        v = gtsam.Values()
        v.insert(X(0), T_prev)
        v.insert(X(1), T_cur)
        np.testing.assert_allclose(f.unwhitenedError(v), 0.0, atol=1e-12)
        assert f.error(v) == pytest.approx(0.0, abs=1e-20)

        delta = d.compose(gtsam.Pose2(*rng.normal(0.0, [0.5, 0.5, 0.4]).tolist()))
        g = make_ego_motion_factor(X(0), X(1), [delta.x(), delta.y(), delta.theta()], cov)
        e = g.unwhitenedError(v)
        assert np.linalg.norm(e) > 0.05
        np.testing.assert_allclose(e, delta.localCoordinates(d), atol=1e-12)

        def h(a, b, g=g):
            vv = gtsam.Values()
            vv.insert(X(0), a)
            vv.insert(X(1), b)
            return g.unwhitenedError(vv)

        Jn = [
            nd.numericalDerivative21(h, T_prev, T_cur),
            nd.numericalDerivative22(h, T_prev, T_cur),
        ]
        R = gtsam.noiseModel.Gaussian.Covariance(cov).R()
        A, b = g.linearize(v).jacobian()
        np.testing.assert_allclose(A, R @ np.hstack(Jn), rtol=0, atol=1e-7 * np.abs(A).max())
        np.testing.assert_allclose(b, -R @ e, atol=1e-10)


def test_ego_motion_rejects_bad_delta():
    with pytest.raises(ValueError):
        make_ego_motion_factor(X(0), X(1), [0.0, float("nan"), 0.0], np.eye(3))
    with pytest.raises(ValueError):
        make_ego_motion_factor(X(0), X(1), [0.0, 0.0], np.eye(3))


# ---------------------------------------------------------------- gaussian_noise


def test_gaussian_noise_accepts_spd():
    rng = np.random.default_rng(206)
    cov = random_cov(rng, 3)
    model = gaussian_noise(cov)
    np.testing.assert_allclose(model.covariance(), cov, rtol=1e-12)
    assert gaussian_noise(np.diag([0.1, 0.2])).dim() == 2


@pytest.mark.parametrize(
    "cov,word",
    [
        (np.array([[1.0, 0.5], [0.0, 1.0]]), "symmetric"),
        (np.array([[1.0, 2.0], [2.0, 1.0]]), "positive definite"),
        (np.zeros((2, 2)), "positive definite"),
        (-np.eye(2), "positive definite"),
        (np.array([[1.0, np.nan], [np.nan, 1.0]]), "non-finite"),
        (np.array([[np.inf, 0.0], [0.0, 1.0]]), "non-finite"),
        (np.ones((2, 3)), "square"),
        (np.ones(2), "square"),
    ],
)
def test_gaussian_noise_rejects(cov, word):
    with pytest.raises(ValueError, match=word):
        gaussian_noise(cov)


def test_factories_reject_bad_covariance_and_measurement():
    with pytest.raises(ValueError):
        make_relative_position_factor(X(0), L(0), [1.0, 2.0], np.array([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.raises(ValueError):
        make_velocity_factor(X(0), L(0), L(1), [1.0, float("nan")], np.eye(2))
    with pytest.raises(ValueError):
        make_relative_position_factor(X(0), L(0), [1.0, 2.0, 3.0], np.eye(2))
