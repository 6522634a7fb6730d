"""Tests of factors.motion: the C++ constant-velocity factor against the CustomFactor one."""

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L
from gtsam.utils import numerical_derivative as nd

from factors import (
    constant_velocity_error,
    make_constant_velocity_custom_factor,
    make_constant_velocity_factor,
)
from factors.motion import constant_velocity_factor_error

SIGMA = 0.15
KEYS = (L(3), L(7), L(11))  # non-contiguous keys on purpose


def random_values(rng):
    pts = [rng.uniform(-10, 10, 2) for _ in KEYS]
    v = gtsam.Values()
    for k, p in zip(KEYS, pts):
        v.insert(k, p)
    return pts, v


def test_error_formula():
    rng = np.random.default_rng(301)
    p0, p1, p2 = rng.normal(size=(3, 2))
    np.testing.assert_allclose(constant_velocity_error(p0, p1, p2), p2 - 2 * p1 + p0, atol=0)
    np.testing.assert_allclose(constant_velocity_error([0, 0], [1, 1], [2, 2]), 0.0, atol=0)


def test_cpp_and_custom_factor_agree():
    rng = np.random.default_rng(302)
    lcf = make_constant_velocity_factor(*KEYS, SIGMA)
    custom = make_constant_velocity_custom_factor(*KEYS, SIGMA)
    assert isinstance(lcf, gtsam.LinearContainerFactor)
    assert list(lcf.keys()) == list(KEYS)
    for _ in range(25):
        pts, v = random_values(rng)
        e = constant_velocity_error(*pts)
        assert np.linalg.norm(e) > 0.1
        expected = 0.5 * np.sum((e / SIGMA) ** 2)
        assert lcf.error(v) == pytest.approx(expected, rel=1e-12)
        assert custom.error(v) == pytest.approx(expected, rel=1e-12)
        np.testing.assert_allclose(custom.unwhitenedError(v), e, atol=1e-12)
        A_c, b_c = lcf.linearize(v).jacobian()
        A_p, b_p = custom.linearize(v).jacobian()
        np.testing.assert_allclose(A_c, A_p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b_c, b_p, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b_c, -e / SIGMA, rtol=0, atol=1e-9)


def test_jacobians_match_numerical():
    rng = np.random.default_rng(303)
    lcf = make_constant_velocity_factor(*KEYS, SIGMA)
    custom = make_constant_velocity_custom_factor(*KEYS, SIGMA)
    for _ in range(20):
        pts, v = random_values(rng)
        assert np.linalg.norm(constant_velocity_error(*pts)) > 0.1
        Jn = [
            nd.numericalDerivative31(constant_velocity_error, *pts),
            nd.numericalDerivative32(constant_velocity_error, *pts),
            nd.numericalDerivative33(constant_velocity_error, *pts),
        ]
        H = gtsam.JacobianVector()
        for _k in KEYS:
            H.append(np.zeros((2, 2)))
        e = constant_velocity_factor_error(custom, v, H)
        np.testing.assert_allclose(e, constant_velocity_error(*pts), atol=1e-12)
        for i in range(3):
            np.testing.assert_allclose(H[i], Jn[i], atol=1e-8)
        A, _ = lcf.linearize(v).jacobian()
        np.testing.assert_allclose(A, np.hstack(Jn) / SIGMA, atol=1e-7)


def test_rejects_bad_sigma():
    for s in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError):
            make_constant_velocity_factor(*KEYS, s)
        with pytest.raises(ValueError):
            make_constant_velocity_custom_factor(*KEYS, s)
