"""Odometry factors: the gyro factor's Jacobians against central differences at random points
with a non-zero error, wrapping, whitening; the full reading is gtsam's BetweenFactorPose2."""

import math

import gtsam
import numpy as np
import pytest

from factors.odometry import gyro_error, make_gyro_factor, make_odometry_factor

EPS = 1e-6
X0, X1 = gtsam.symbol("x", 0), gtsam.symbol("x", 1)


def rpose(rng):
    return gtsam.Pose2(*rng.uniform(-5, 5, 2).tolist(), float(rng.uniform(-math.pi, math.pi)))


def values(T0, T1):
    v = gtsam.Values()
    v.insert(X0, T0)
    v.insert(X1, T1)
    return v


def test_gyro_jacobians_match_central_differences():
    rng = np.random.default_rng(5)
    for _ in range(20):
        T0, T1, dyaw = rpose(rng), rpose(rng), float(rng.uniform(-0.5, 0.5))
        f = make_gyro_factor(X0, X1, dyaw, 0.01)
        v = values(T0, T1)
        assert abs(f.unwhitenedError(v)[0]) > 1e-3
        J = f.linearize(v).jacobian()[0] * 0.01  # whitened -> raw
        for key, T, cols in ((X0, T0, slice(0, 3)), (X1, T1, slice(3, 6))):
            num = []
            for i in range(3):
                d = np.zeros(3)
                d[i] = EPS
                vp, vm = gtsam.Values(v), gtsam.Values(v)
                vp.update(key, T.retract(d))
                vm.update(key, T.retract(-d))
                num.append((f.unwhitenedError(vp)[0] - f.unwhitenedError(vm)[0]) / (2 * EPS))
            np.testing.assert_allclose(J[0, cols], num, atol=1e-7)


def test_gyro_error_wraps_and_whitens():
    assert gyro_error(3.1, -3.1, 0.0) == pytest.approx(2 * math.pi - 6.2)
    f = make_gyro_factor(X0, X1, 0.1, 0.02)
    v = values(gtsam.Pose2(0, 0, 0.0), gtsam.Pose2(1, 2, 0.15))
    assert f.error(v) == pytest.approx(0.5 * (0.05 / 0.02) ** 2)


def test_full_reading_is_a_between_factor_with_the_stated_sigmas():
    f = make_odometry_factor(X0, X1, [0.5, 0.0, 0.1], [0.02, 0.02, 0.01])
    assert isinstance(f, gtsam.BetweenFactorPose2)
    T0 = gtsam.Pose2(1.0, 2.0, 0.3)
    v = values(T0, T0.compose(gtsam.Pose2(0.5, 0.0, 0.1)))
    assert f.error(v) == pytest.approx(0.0, abs=1e-12)
    v = values(T0, T0.compose(gtsam.Pose2(0.54, 0.0, 0.1)))
    assert f.error(v) == pytest.approx(0.5 * (0.04 / 0.02) ** 2, rel=1e-6)


@pytest.mark.parametrize("bad", [[0.0, 0.1, 0.1], [0.1, math.nan, 0.1], [0.1, 0.1]])
def test_bad_sigmas_are_refused(bad):
    with pytest.raises(ValueError):
        make_odometry_factor(X0, X1, [0.5, 0, 0], bad)
    with pytest.raises(ValueError):
        make_gyro_factor(X0, X1, 0.1, 0.0)


B = gtsam.symbol("b", 0)


def _num_all(f, v):
    """Central differences of the unwhitened error over [T0 (3), T1 (3), b (1)]."""
    cols = []
    for key, dim in ((X0, 3), (X1, 3), (B, 1)):
        for i in range(dim):
            d = np.zeros(dim)
            d[i] = EPS
            vp, vm = gtsam.Values(v), gtsam.Values(v)
            if dim == 3:
                vp.update(key, v.atPose2(key).retract(d))
                vm.update(key, v.atPose2(key).retract(-d))
            else:
                vp.update(key, v.atVector(key) + d)
                vm.update(key, v.atVector(key) - d)
            cols.append((f.unwhitenedError(vp) - f.unwhitenedError(vm)) / (2 * EPS))
    return np.column_stack(cols)


@pytest.mark.parametrize("kind", ["full", "gyro"])
def test_biased_factors_jacobians_match_central_differences(kind):
    from factors.odometry import make_biased_gyro_factor, make_biased_odometry_factor

    rng = np.random.default_rng(9)
    for _ in range(20):
        v = values(rpose(rng), rpose(rng))
        v.insert(B, np.array([rng.normal(0, 0.05)]))
        if kind == "full":
            f = make_biased_odometry_factor(X0, X1, B, rng.normal(0, 0.5, 3), [0.02, 0.02, 0.01])
            s = np.array([0.02, 0.02, 0.01])
        else:
            f = make_biased_gyro_factor(X0, X1, B, float(rng.normal(0, 0.3)), 0.01)
            s = np.array([0.01])
        assert np.linalg.norm(f.unwhitenedError(v)) > 1e-3
        A = f.linearize(v).jacobian()[0] * s[:, None]
        np.testing.assert_allclose(A, _num_all(f, v), atol=1e-6)


def test_a_bias_equal_to_the_readings_error_gives_zero_error():
    from factors.odometry import make_biased_odometry_factor

    T0 = gtsam.Pose2(1.0, 2.0, 0.3)
    T1 = T0.compose(gtsam.Pose2(0.5, 0.02, 0.1))
    v = values(T0, T1)
    v.insert(B, np.array([0.004]))
    f = make_biased_odometry_factor(X0, X1, B, [0.5, 0.02, 0.104], [0.02, 0.02, 0.01])
    assert f.error(v) == pytest.approx(0.0, abs=1e-16)


def _whitened_error_cov_of_reading_noise(make, reading, sigma, v):
    """``W diag(sigma^2) W^T``: the covariance of the factor's whitened error at ``v`` under
    noise ``diag(sigma^2)`` on the reading vector ``[dx, dy, dyaw]``, to first order, with W
    the central-difference Jacobian of that error w.r.t. the reading (the noise model the
    factor of ``reading`` has, held fixed)."""
    nm = make(reading).noiseModel()
    cols = []
    for i in range(3):
        d = np.zeros(3)
        d[i] = EPS
        ep, em = make(reading + d).unwhitenedError(v), make(reading - d).unwhitenedError(v)
        cols.append((nm.whiten(ep) - nm.whiten(em)) / (2 * EPS))
    W = np.column_stack(cols)
    return W @ np.diag(np.asarray(sigma) ** 2) @ W.T


@pytest.mark.parametrize("biased", [False, True])
def test_full_reading_noise_is_the_stated_sigma_of_the_reading_vector(biased):
    """FORMAT.md: ``odometry_sigma`` is the std of ``[dx, dy, dyaw]``, ``dx, dy`` in camera
    t - 1's axes. With ``sigma_x != sigma_y`` and a turn (dyaw = 0.3), noise of that
    covariance on the reading whitens to the identity in the factor's error (plain and
    biased factors, at poses the reading fits, camera t - 1 turned anywhere); a
    ``Diagonal.Sigmas(sigma)`` on the tangent (the factor before) gives cross terms of 0.75."""
    from factors.odometry import make_biased_odometry_factor

    rng = np.random.default_rng(17)
    reading, sigma = np.array([0.4, 0.05, 0.3]), np.array([0.03, 0.01, 0.02])
    for _ in range(5):
        T0 = rpose(rng)
        v = values(T0, T0.compose(gtsam.Pose2(*reading)))
        if biased:
            v.insert(B, np.zeros(1))

            def make(r):
                return make_biased_odometry_factor(X0, X1, B, r, sigma)
        else:
            def make(r):
                return make_odometry_factor(X0, X1, r, sigma)
        assert np.linalg.norm(make(reading).unwhitenedError(v)) < 1e-12
        np.testing.assert_allclose(_whitened_error_cov_of_reading_noise(make, reading, sigma, v),
                                   np.eye(3), atol=1e-6)


def test_the_noise_is_ego_cov_to_tangent_and_diagonal_where_sigma_x_equals_sigma_y():
    """:func:`factors.odometry.odometry_noise` is the network's ego-motion conversion
    (``geometry.ego_cov_to_tangent``) of ``diag(sigma^2)``; with ``sigma_x == sigma_y`` the
    rotation changes nothing and the model is ``Diagonal.Sigmas(sigma)`` itself, the stated
    sigmas bit for bit (the factor every shipped file had before)."""
    from factors.odometry import odometry_noise
    from hybrid_vb import geometry as geo

    reading = np.array([0.4, 0.05, 0.3])
    for sigma in ([0.03, 0.01, 0.02], [0.01, 0.05, 0.004]):
        nm = odometry_noise(reading, sigma)
        np.testing.assert_allclose(nm.covariance(), geo.ego_cov_to_tangent(
            reading, np.diag(np.square(sigma))), rtol=1e-12, atol=1e-18)
    sigma = np.array([0.020573040611440982, 0.020573040611440982, 0.01044030650891055])
    nm = odometry_noise(reading, sigma)
    assert type(nm) is gtsam.noiseModel.Diagonal
    np.testing.assert_array_equal(nm.sigmas(), sigma)
