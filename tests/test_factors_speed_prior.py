"""Speed-prior max-mixture factors: Jacobians against central differences at random points
with a non-zero error (both modes), mode choice, whitening."""

import math

import gtsam
import numpy as np
import pytest

from factors.speed_prior import (
    SpeedPrior,
    make_camera_speed_factor,
    make_point_speed_factor,
    speed_error,
)

EPS = 1e-6
P0, P1 = gtsam.symbol("p", 0), gtsam.symbol("p", 1)
X0, X1 = gtsam.symbol("x", 0), gtsam.symbol("x", 1)
PRIOR = SpeedPrior()


def _num(f, v, key, dim, retract):
    cols = []
    for i in range(dim):
        d = np.zeros(dim)
        d[i] = EPS
        vp, vm = gtsam.Values(v), gtsam.Values(v)
        retract(vp, key, d)
        retract(vm, key, -d)
        cols.append((f.unwhitenedError(vp) - f.unwhitenedError(vm)) / (2 * EPS))
    return np.column_stack(cols)


def test_point_factor_jacobians_in_both_modes():
    rng = np.random.default_rng(2)
    modes = set()
    for _ in range(40):
        p0 = rng.uniform(-5, 5, 2)
        step = rng.normal(0, 1) * np.array([0.6, 0.4]) * rng.choice([0.05, 1.0])
        v = gtsam.Values()
        v.insert(P0, p0)
        v.insert(P1, p0 + step)
        f = make_point_speed_factor(P0, P1, PRIOR)
        e, _, mode = speed_error(step, PRIOR)
        if np.linalg.norm(e) < 1e-3 or abs(np.linalg.norm(step) - PRIOR.mu_walk) < 1e-3:
            continue
        modes.add(mode)
        lin = f.linearize(v)
        A = lin.jacobian()[0]

        def up(vals, key, d):
            vals.update(key, vals.atPoint2(key) + d)
        num = np.hstack([_num(f, v, P0, 2, up), _num(f, v, P1, 2, up)])
        np.testing.assert_allclose(A, num, atol=1e-5)
    assert modes == {"walk", "stand"}


def test_camera_factor_jacobians_in_both_modes():
    """Central differences on the Pose2 tangents at seeded random poses, for walking steps
    (0.1 - 0.9 m) and standing ones (under 0.03 m, any direction; the error is v / sigma,
    non-zero), both modes seen."""
    rng = np.random.default_rng(3)
    modes = []
    for i in range(40):
        T0 = gtsam.Pose2(*rng.uniform(-5, 5, 2).tolist(), float(rng.uniform(-math.pi, math.pi)))
        if i % 2:
            step = [float(rng.uniform(0.1, 0.9)), float(rng.normal(0, 0.1))]
        else:
            a = rng.uniform(-math.pi, math.pi)
            step = (rng.uniform(0.003, 0.03) * np.array([math.cos(a), math.sin(a)])).tolist()
        T1 = T0.compose(gtsam.Pose2(*step, float(rng.normal(0, 0.3))))
        d = T0.between(T1)
        e, _, mode = speed_error(np.array([d.x(), d.y()]), PRIOR)
        assert np.linalg.norm(e) > 1e-2  # not at a zero of the error
        modes.append(mode)
        v = gtsam.Values()
        v.insert(X0, T0)
        v.insert(X1, T1)
        f = make_camera_speed_factor(X0, X1, PRIOR)

        def up(vals, key, d):
            vals.update(key, vals.atPose2(key).retract(d))
        A = f.linearize(v).jacobian()[0]
        num = np.hstack([_num(f, v, X0, 3, up), _num(f, v, X1, 3, up)])
        np.testing.assert_allclose(A, num, atol=1e-5 * max(1.0, np.abs(num).max()))
    assert modes.count("stand") == 20 and modes.count("walk") >= 18


def test_modes_and_whitening():
    e, _, mode = speed_error(np.array([0.01, 0.0]), PRIOR)
    assert mode == "stand"
    np.testing.assert_allclose(e, [0.01 / PRIOR.sigma_stand, 0.0])
    e, _, mode = speed_error(np.array([0.0, 0.5]), PRIOR)
    assert mode == "walk" and e[0] == pytest.approx((0.5 - 0.44) / 0.19)
    with pytest.raises(ValueError):
        SpeedPrior(w_stand=0.0)
