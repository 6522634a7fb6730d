"""Tests of factors.reprojection: error, Jacobians, cheirality guard, Huber, end-to-end."""

import math

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X
from gtsam.utils.numerical_derivative import numericalDerivative21, numericalDerivative22

from factors import make_relative_position_factor, make_reprojection_factor, project_ground_points
from factors.reprojection import (
    reprojection_error,
    reprojection_error_with_jacobians,
    reprojection_params,
)

K = np.array([[520.0, 0.0, 320.0], [0.0, 480.0, 240.0], [0.0, 0.0, 1.0]])
CAM_H = 1.6
HALF_H = 0.85
SIGMA = 2.0
MIN_DEPTH = 0.1


def random_pose(rng) -> gtsam.Pose2:
    return gtsam.Pose2(*rng.uniform(-5, 5, 2).tolist(), float(rng.uniform(-math.pi, math.pi)))


def point_at(pose: gtsam.Pose2, a: float, b: float) -> np.ndarray:
    """World point with camera-ground coordinates (a forward, b left)."""
    return pose.transformFrom(np.array([a, b]))


def inline_projection(pose: gtsam.Pose2, point: np.ndarray, half_height=HALF_H) -> np.ndarray:
    a, b = pose.transformTo(point)
    return np.array([K[0, 0] * (-b) / a + K[0, 2], K[1, 1] * (CAM_H - half_height) / a + K[1, 2]])


def make_values(pose, point) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(X(0), pose)
    v.insert(L(0), point)
    return v


def numerical_jacobians(params, pose, point):
    def h(T, p):
        return reprojection_error_with_jacobians(params, T, p, False)[0]

    return numericalDerivative21(h, pose, point), numericalDerivative22(h, pose, point)


def assert_jac_close(J, Jn):
    scale = max(1.0, float(np.max(np.abs(Jn))))
    np.testing.assert_allclose(J, Jn, rtol=0, atol=1e-6 * scale)


def front_cases(rng, n=25):
    for _ in range(n):
        pose = random_pose(rng)
        point = point_at(pose, rng.uniform(1.0, 20.0), rng.uniform(-5.0, 5.0))
        uv = inline_projection(pose, point) + rng.normal(0.0, 30.0, 2)
        yield pose, point, uv


def test_error_matches_projection_and_inline_formula():
    rng = np.random.default_rng(101)
    for pose, point, uv in front_cases(rng):
        params = reprojection_params(uv, K, CAM_H, HALF_H, MIN_DEPTH)
        e, J = reprojection_error_with_jacobians(params, pose, point, True)
        proj = project_ground_points(
            [pose.x(), pose.y(), pose.theta()], point[None], K, CAM_H, HALF_H
        )
        assert e.dtype == np.float64 and e.shape == (2,)
        np.testing.assert_allclose(e, proj[0] - uv, rtol=0, atol=1e-9)
        np.testing.assert_allclose(e, inline_projection(pose, point) - uv, rtol=0, atol=1e-9)
        e_only, none = reprojection_error_with_jacobians(params, pose, point, False)
        assert none is None
        np.testing.assert_array_equal(e_only, e)
        assert [j.shape for j in J] == [(2, 3), (2, 2)]


def test_project_ground_points_vectorised():
    rng = np.random.default_rng(102)
    pose = random_pose(rng)
    pts = np.stack([point_at(pose, rng.uniform(1, 20), rng.uniform(-4, 4)) for _ in range(7)])
    hh = rng.uniform(0.7, 0.95, 7)
    uv = project_ground_points([pose.x(), pose.y(), pose.theta()], pts, K, CAM_H, hh)
    assert uv.shape == (7, 2)
    for i in range(7):
        np.testing.assert_allclose(uv[i], inline_projection(pose, pts[i], hh[i]), atol=1e-9)
    uv_scalar = project_ground_points([pose.x(), pose.y(), pose.theta()], pts, K, CAM_H, 0.8)
    assert uv_scalar.shape == (7, 2)


def test_jacobians_match_numerical_in_front():
    rng = np.random.default_rng(103)
    for pose, point, uv in front_cases(rng):
        params = reprojection_params(uv, K, CAM_H, HALF_H, MIN_DEPTH)
        e, (Jt, Jp) = reprojection_error_with_jacobians(params, pose, point)
        assert np.linalg.norm(e) > 1.0
        Jtn, Jpn = numerical_jacobians(params, pose, point)
        assert_jac_close(Jt, Jtn)
        assert_jac_close(Jp, Jpn)


def test_jacobians_match_numerical_in_guarded_branch():
    rng = np.random.default_rng(104)
    for _ in range(25):
        pose = random_pose(rng)
        point = point_at(pose, rng.uniform(-30.0, MIN_DEPTH - 0.05), rng.uniform(-10.0, 10.0))
        uv = rng.uniform([0, 0], [640, 480])
        params = reprojection_params(uv, K, CAM_H, HALF_H, MIN_DEPTH)
        e, (Jt, Jp) = reprojection_error_with_jacobians(params, pose, point)
        assert np.linalg.norm(e) > 1.0
        Jtn, Jpn = numerical_jacobians(params, pose, point)
        assert_jac_close(Jt, Jtn)
        assert_jac_close(Jp, Jpn)


def test_callback_fills_raw_jacobians_like_wrapper():
    rng = np.random.default_rng(105)
    for pose, point, uv in front_cases(rng, 5):
        f = make_reprojection_factor(X(0), L(0), uv, K, CAM_H, HALF_H, SIGMA)
        params = reprojection_params(uv, K, CAM_H, HALF_H, MIN_DEPTH)
        H = gtsam.JacobianVector()
        H.append(np.zeros((2, 3)))
        H.append(np.zeros((2, 2)))
        e = reprojection_error(params, f, make_values(pose, point), H)
        e_ref, J_ref = reprojection_error_with_jacobians(params, pose, point)
        np.testing.assert_array_equal(e, e_ref)
        np.testing.assert_array_equal(H[0], J_ref[0])
        np.testing.assert_array_equal(H[1], J_ref[1])
        np.testing.assert_array_equal(
            reprojection_error(params, f, make_values(pose, point), None), e_ref
        )


def test_factor_error_and_whitened_linearization():
    rng = np.random.default_rng(106)
    for pose, point, uv in front_cases(rng, 10):
        f = make_reprojection_factor(X(0), L(0), uv, K, CAM_H, HALF_H, SIGMA)
        v = make_values(pose, point)
        params = reprojection_params(uv, K, CAM_H, HALF_H, MIN_DEPTH)
        e, (Jt, Jp) = reprojection_error_with_jacobians(params, pose, point)
        np.testing.assert_allclose(f.unwhitenedError(v), e, atol=1e-12)
        assert f.error(v) == pytest.approx(0.5 * np.sum((e / SIGMA) ** 2), rel=1e-12)
        A, b = f.linearize(v).jacobian()
        np.testing.assert_allclose(A, np.hstack([Jt, Jp]) / SIGMA, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b, -e / SIGMA, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "a,b",
    [
        (0.0, 0.0),
        (-0.0, 1.0),
        (1e-12, 0.0),
        (-1e-12, -2.0),
        (1e-3, 0.5),
        (-1.0, 0.0),
        (-1e6, 3.0),
        (-1.0, 1e6),
        (0.0, -1e6),
        (MIN_DEPTH - 1e-12, 0.0),
        (2.0, 1e6),
    ],
)
def test_cheirality_finite_and_large(a, b):
    pose = gtsam.Pose2(1.0, -2.0, 0.7)
    point = point_at(pose, a, b)
    uv = np.array([320.0, 300.0])
    f = make_reprojection_factor(X(0), L(0), uv, K, CAM_H, HALF_H, SIGMA)
    v = make_values(pose, point)
    e = f.unwhitenedError(v)
    assert np.all(np.isfinite(e))
    assert np.linalg.norm(e) > 100.0
    assert math.isfinite(f.error(v))
    A, rhs = f.linearize(v).jacobian()
    assert np.all(np.isfinite(A)) and np.all(np.isfinite(rhs))
    if a < MIN_DEPTH - 1e-9:  # deeper behind = larger error
        e_behind = f.unwhitenedError(make_values(pose, point_at(pose, a - 1.0, b)))
        assert np.all(e_behind > e)


@pytest.mark.parametrize("a", [0.0, -0.0, 5e-324, -1e6, MIN_DEPTH, np.nextafter(MIN_DEPTH, 0)])
def test_cheirality_exact_depths(a):
    """Identity pose, so the depth a is exactly the point's x (no round-off)."""
    pose = gtsam.Pose2(0.0, 0.0, 0.0)
    params = reprojection_params([320.0, 240.0], K, CAM_H, HALF_H, MIN_DEPTH)
    for b in (0.0, 2.0, -1e6):
        point = np.array([a, b])
        assert pose.transformTo(point)[0] == a
        e, J = reprojection_error_with_jacobians(params, pose, point)
        assert np.all(np.isfinite(e)) and all(np.all(np.isfinite(j)) for j in J)
        # the v residual alone is fy * Y / a >= fy * 0.75 / min_depth = 3600 px
        assert e[1] > 3000.0


def test_guard_continuous_at_min_depth():
    rng = np.random.default_rng(107)
    for _ in range(20):
        pose = random_pose(rng)
        b = rng.uniform(-3, 3)
        uv = rng.uniform([0, 0], [640, 480])
        params = reprojection_params(uv, K, CAM_H, HALF_H, MIN_DEPTH)
        eps = 1e-9
        e_in = reprojection_error_with_jacobians(
            params, pose, point_at(pose, MIN_DEPTH + eps, b), False
        )[0]
        e_out = reprojection_error_with_jacobians(
            params, pose, point_at(pose, MIN_DEPTH - eps, b), False
        )[0]
        # slope is O(fx / min_depth^2 * |b|) ~ 2e5 px/m, so a 2e-9 m step moves < 1e-3 px
        np.testing.assert_allclose(e_in, e_out, rtol=0, atol=2e-3)


def test_huber_downweights_outlier_and_linearizes():
    pose = gtsam.Pose2(0.5, 0.2, 0.3)
    point = point_at(pose, 6.0, 1.0)
    uv_true = inline_projection(pose, point)
    v = make_values(pose, point)
    for offset, is_outlier in ((np.array([150.0, -80.0]), True), (np.array([1.0, 0.5]), False)):
        uv = uv_true + offset
        gauss = make_reprojection_factor(X(0), L(0), uv, K, CAM_H, HALF_H, SIGMA)
        huber = make_reprojection_factor(X(0), L(0), uv, K, CAM_H, HALF_H, SIGMA, huber_k=1.345)
        np.testing.assert_allclose(huber.unwhitenedError(v), gauss.unwhitenedError(v))
        if is_outlier:
            assert huber.error(v) < 0.5 * gauss.error(v)
        else:
            assert huber.error(v) == pytest.approx(gauss.error(v), rel=1e-12)
        A, b = huber.linearize(v).jacobian()
        assert np.all(np.isfinite(A)) and np.all(np.isfinite(b))
        assert np.linalg.norm(A) > 0.0


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(intrinsics=np.eye(2)),
        dict(sigma_px=0.0),
        dict(sigma_px=float("nan")),
        dict(huber_k=-1.0),
        dict(min_depth=0.0),
        dict(measured_uv=[1.0, float("inf")]),
    ],
)
def test_factory_rejects_bad_inputs(kwargs):
    args = dict(
        measured_uv=[1.0, 2.0],
        intrinsics=K,
        camera_height=CAM_H,
        half_height=HALF_H,
        sigma_px=SIGMA,
    )
    args.update(kwargs)
    with pytest.raises(ValueError):
        make_reprojection_factor(X(0), L(0), **args)


def test_end_to_end_two_cameras_converge():
    rng = np.random.default_rng(108)
    T0 = gtsam.Pose2(0.0, 0.0, 0.0)
    T1 = gtsam.Pose2(0.8, 0.3, 0.15)
    peds = [np.array([rng.uniform(4, 12), rng.uniform(-3, 3)]) for _ in range(6)]
    hh = rng.uniform(0.8, 0.9, len(peds))
    cov = np.array([[0.04, 0.01], [0.01, 0.09]])
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose2(X(0), T0, gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
    for i, p in enumerate(peds):
        for k, T in enumerate((T0, T1)):
            uv = project_ground_points([T.x(), T.y(), T.theta()], p[None], K, CAM_H, hh[i])[0]
            graph.add(make_reprojection_factor(X(k), L(i), uv, K, CAM_H, hh[i], SIGMA, huber_k=3.0))
        graph.add(make_relative_position_factor(X(0), L(i), T0.transformTo(p), cov))
    init = gtsam.Values()
    init.insert(X(0), T0.retract(rng.normal(0, [0.1, 0.1, 0.03])))
    init.insert(X(1), T1.retract(rng.normal(0, [0.2, 0.2, 0.05])))
    for i, p in enumerate(peds):
        init.insert(L(i), p + rng.normal(0, 0.3, 2))
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-20)
    params.setMaxIterations(100)
    result = gtsam.LevenbergMarquardtOptimizer(graph, init, params).optimize()
    assert graph.error(result) < 1e-12
    for k, T in enumerate((T0, T1)):
        np.testing.assert_allclose(T.localCoordinates(result.atPose2(X(k))), 0.0, atol=1e-6)
    for i, p in enumerate(peds):
        np.testing.assert_allclose(result.atPoint2(L(i)), p, atol=1e-6)


def test_anisotropic_row_noise_whitens_each_axis():
    K = np.array([[400.0, 0, 320], [0, 400.0, 240], [0, 0, 1]])
    pose, point = gtsam.Pose2(0.3, -0.2, 0.4), np.array([6.0, 2.0])
    f = make_reprojection_factor(gtsam.symbol("x", 0), gtsam.symbol("p", 0), [300.0, 260.0], K,
                                 1.6, 0.85, 0.5, sigma_v_px=2.0)
    v = gtsam.Values()
    v.insert(gtsam.symbol("x", 0), pose)
    v.insert(gtsam.symbol("p", 0), point)
    e = f.unwhitenedError(v)
    assert f.error(v) == pytest.approx(0.5 * ((e[0] / 0.5) ** 2 + (e[1] / 2.0) ** 2))
    with pytest.raises(ValueError):
        make_reprojection_factor(1, 2, [1.0, 1.0], K, 1.6, 0.85, 0.5, sigma_v_px=-1.0)
