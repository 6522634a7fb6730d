"""Camera constant-velocity factor: Jacobians against central differences at random points
with a non-zero error, zero error for a constant motion, whitening, bad sigmas."""

import math

import gtsam
import numpy as np
import pytest

from factors.camera_motion import (
    camera_cv_error_with_jacobians,
    make_camera_constant_velocity_factor,
)

EPS = 1e-6


def rpose(rng):
    return gtsam.Pose2(*rng.uniform(-5, 5, 2).tolist(), float(rng.uniform(-math.pi, math.pi)))


def num_jac(f, p):
    cols = []
    for i in range(3):
        d = np.zeros(3)
        d[i] = EPS
        cols.append((f(p.retract(d)) - f(p.retract(-d))) / (2 * EPS))
    return np.column_stack(cols)


def test_jacobians_match_central_differences():
    rng = np.random.default_rng(11)
    for _ in range(30):
        T0, T1, T2 = rpose(rng), rpose(rng), rpose(rng)
        e, (J0, J1, J2) = camera_cv_error_with_jacobians(T0, T1, T2)
        assert np.linalg.norm(e) > 1e-3
        for J, which in ((J0, 0), (J1, 1), (J2, 2)):
            def f(p, which=which):
                T = [T0, T1, T2]
                T[which] = p
                return camera_cv_error_with_jacobians(*T, jacobians=False)[0]
            Jn = num_jac(f, [T0, T1, T2][which])
            np.testing.assert_allclose(J, Jn, atol=1e-6 * max(1.0, np.abs(Jn).max()))


def test_constant_motion_has_zero_error_and_a_changed_one_does_not():
    T0 = gtsam.Pose2(1.0, -2.0, 0.3)
    D = gtsam.Pose2(0.5, 0.05, 0.1)
    T1 = T0.compose(D)
    T2 = T1.compose(D)
    np.testing.assert_allclose(camera_cv_error_with_jacobians(T0, T1, T2, False)[0], 0,
                               atol=1e-12)
    T2b = T1.compose(gtsam.Pose2(0.7, 0.05, 0.1))  # 0.2 m/step faster, same heading change
    e = camera_cv_error_with_jacobians(T0, T1, T2b, False)[0]
    # D1^-1 D2: the 0.2 m seen from the end of the first step (turned by 0.1 rad), no turn
    np.testing.assert_allclose(e, [0.2 * math.cos(0.1), -0.2 * math.sin(0.1), 0.0],
                               atol=1e-12)


def test_factor_whitens_with_the_sigmas():
    sig = np.array([0.1, 0.05, 0.02])
    f = make_camera_constant_velocity_factor(1, 2, 3, sig)
    v = gtsam.Values()
    T0 = gtsam.Pose2(0, 0, 0)
    v.insert(1, T0)
    v.insert(2, gtsam.Pose2(0.5, 0, 0))
    v.insert(3, gtsam.Pose2(1.2, 0, 0))  # forward change 0.2
    assert f.error(v) == pytest.approx(0.5 * (0.2 / 0.1) ** 2)
    with pytest.raises(ValueError, match="sigmas"):
        make_camera_constant_velocity_factor(1, 2, 3, [0.1, 0.0, 0.1])
