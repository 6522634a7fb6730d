"""geometry.py against gtsam.Pose2 on random values, numpy == torch, and round trips."""

import gtsam
import numpy as np
import pytest
import torch

from hybrid_vb import geometry as geo


def random_poses(rng, n):
    return np.column_stack([rng.uniform(-20, 20, (n, 2)), rng.uniform(-np.pi, np.pi, n)])


def as_pose2(p):
    return gtsam.Pose2(*p)


def pose_vec(P):
    return np.array([P.x(), P.y(), P.theta()])


def test_compose_between_inverse_match_gtsam():
    rng = np.random.default_rng(1)
    a, b = random_poses(rng, 50), random_poses(rng, 50)
    comp, betw, inv = geo.pose_compose(a, b), geo.pose_between(a, b), geo.pose_inverse(a)
    for i in range(50):
        A, B = as_pose2(a[i]), as_pose2(b[i])
        np.testing.assert_allclose(comp[i], pose_vec(A.compose(B)), atol=1e-12)
        np.testing.assert_allclose(betw[i], pose_vec(A.between(B)), atol=1e-12)
        np.testing.assert_allclose(inv[i], pose_vec(A.inverse()), atol=1e-12)


def test_transform_to_from_match_gtsam():
    rng = np.random.default_rng(2)
    poses, pts = random_poses(rng, 50), rng.uniform(-30, 30, (50, 2))
    to, fr = geo.transform_to(poses, pts), geo.transform_from(poses, pts)
    for i in range(50):
        P = as_pose2(poses[i])
        np.testing.assert_allclose(to[i], P.transformTo(pts[i]), atol=1e-12)
        np.testing.assert_allclose(fr[i], P.transformFrom(pts[i]), atol=1e-12)
    np.testing.assert_allclose(geo.transform_from(poses, to), pts, atol=1e-10)


def test_broadcast_pose_over_points():
    rng = np.random.default_rng(3)
    poses, pts = random_poses(rng, 4), rng.uniform(-5, 5, (4, 7, 2))
    out = geo.transform_to(poses[:, None, :], pts)
    assert out.shape == (4, 7, 2)
    np.testing.assert_allclose(out[2, 3], as_pose2(poses[2]).transformTo(pts[2, 3]), atol=1e-12)


def test_wrap_angle_range():
    rng = np.random.default_rng(4)
    a = rng.uniform(-50, 50, 1000)
    w = geo.wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)


def test_rotate_cov_world_matches_explicit_jacobian():
    rng = np.random.default_rng(5)
    # Body-frame perturbation xi maps to world (x, y, yaw) perturbation blkdiag(R, 1) xi.
    pose = random_poses(rng, 1)[0]
    A = rng.standard_normal((3, 3))
    cov = A @ A.T
    B = np.eye(3)
    B[:2, :2] = geo.rot2(pose[2])
    np.testing.assert_allclose(geo.rotate_cov_world(cov, pose[2]), B @ cov @ B.T, atol=1e-12)
    # and against gtsam: world perturbation of retract(xi) to first order
    P = as_pose2(pose)
    eps = 1e-7
    J = np.column_stack([(pose_vec(P.retract(eps * e)) - pose) / eps for e in np.eye(3)])
    np.testing.assert_allclose(J, B, atol=1e-5)


def test_projection_matches_pinhole_definition():
    rng = np.random.default_rng(6)
    K = np.array([[400.0, 0, 320], [0, 410.0, 240], [0, 0, 1]])
    p = np.column_stack([rng.uniform(1, 20, 30), rng.uniform(-10, 10, 30)])
    h, cam_h = rng.uniform(1.5, 1.9, 30), 1.6
    uv = geo.project_half_height(p, h, cam_h, K)
    X, Y, Z = -p[:, 1], cam_h - h / 2, p[:, 0]
    np.testing.assert_allclose(uv[:, 0], 400 * X / Z + 320, atol=1e-12)
    np.testing.assert_allclose(uv[:, 1], 410 * Y / Z + 240, atol=1e-12)
    box = geo.box_from_ground(p, h, 0.5, cam_h, K)
    np.testing.assert_allclose(geo.box_centre(box), uv, atol=1e-9)
    np.testing.assert_allclose(box[:, 3] - box[:, 1], 410 * h / Z, atol=1e-9)


def test_backprojection_round_trips():
    rng = np.random.default_rng(7)
    K = np.array([[369.5, 0, 640], [0, 369.5, 360], [0, 0, 1]])
    p = np.column_stack([rng.uniform(0.6, 25, 40), rng.uniform(-15, 15, 40)])
    h = 1.7
    uv = geo.project_half_height(p, h, 1.6, K)
    np.testing.assert_allclose(geo.backproject_box_centre(uv, h, 1.6, K), p, rtol=1e-10)
    box = geo.box_from_ground(p, rng.uniform(1.5, 1.9, 40), 0.5, 1.6, K)
    np.testing.assert_allclose(geo.backproject_foot(box, 1.6, K), p, rtol=1e-10)


@pytest.mark.parametrize("name", ["pose_compose", "pose_between"])
def test_numpy_equals_torch_pose_ops(name):
    rng = np.random.default_rng(8)
    a, b = random_poses(rng, 20), random_poses(rng, 20)
    f = getattr(geo, name)
    out_t = f(torch.tensor(a), torch.tensor(b))
    assert isinstance(out_t, torch.Tensor)
    np.testing.assert_allclose(out_t.numpy(), f(a, b), atol=1e-12)


def test_numpy_equals_torch_point_ops_and_grad():
    rng = np.random.default_rng(9)
    poses, pts = random_poses(rng, 10), rng.uniform(-10, 10, (10, 2))
    K = np.array([[369.5, 0, 640], [0, 369.5, 360], [0, 0, 1]])
    tp = torch.tensor(poses, requires_grad=True)
    tq = torch.tensor(pts)
    for f in (geo.transform_to, geo.transform_from):
        np.testing.assert_allclose(f(tp, tq).detach().numpy(), f(poses, pts), atol=1e-12)
    cam = np.abs(pts) + 1.0
    out = geo.project_half_height(torch.tensor(cam, requires_grad=True), 1.7, 1.6,
                                  torch.tensor(K))
    np.testing.assert_allclose(out.detach().numpy(), geo.project_half_height(cam, 1.7, 1.6, K),
                               atol=1e-10)
    box = geo.box_from_ground(cam, 1.7, 0.5, 1.6, K)
    np.testing.assert_allclose(geo.backproject_foot(torch.tensor(box), 1.6, torch.tensor(K))
                               .numpy(), geo.backproject_foot(box, 1.6, K), atol=1e-10)
    np.testing.assert_allclose(geo.pose_inverse(tp).detach().numpy(), geo.pose_inverse(poses),
                               atol=1e-12)
    # differentiable: gradient of transform_to w.r.t. yaw matches finite differences
    loss = geo.transform_to(tp, tq).sum()
    loss.backward()
    eps = 1e-6
    hi, lo = poses.copy(), poses.copy()
    hi[:, 2] += eps
    lo[:, 2] -= eps
    fd = (geo.transform_to(hi, pts).sum(-1) - geo.transform_to(lo, pts).sum(-1)) / (2 * eps)
    np.testing.assert_allclose(tp.grad[:, 2].numpy(), fd, rtol=1e-7, atol=1e-7)
    ang = torch.tensor(rng.uniform(-10, 10, 5))
    np.testing.assert_allclose(geo.wrap_angle(ang).numpy(), geo.wrap_angle(ang.numpy()),
                               atol=1e-12)
    np.testing.assert_allclose(geo.rot2(ang).numpy(), geo.rot2(ang.numpy()), atol=1e-12)


def test_ego_covariance_to_pose2_tangent_first_order():
    """Perturbing the vector [dx, dy, dyaw] by d moves Logmap(ego^-1 (ego + d)) by M d: the
    central-difference Jacobian J of gtsam's localCoordinates, at seeded random ego-motions
    (either sign of yaw, up to +-pi), gives J C J^T; batched == one by one; torch == numpy."""
    rng = np.random.default_rng(10)
    egos = np.column_stack([rng.uniform(-2, 2, (20, 2)), rng.uniform(-np.pi, np.pi, 20)])
    covs = []
    for ego in egos:
        E = gtsam.Pose2(*ego)
        eps = 1e-6
        J = np.column_stack([(E.localCoordinates(gtsam.Pose2(*(ego + eps * e))) -
                              E.localCoordinates(gtsam.Pose2(*(ego - eps * e)))) / (2 * eps)
                             for e in np.eye(3)])
        A = rng.standard_normal((3, 3))
        C = A @ A.T
        covs.append(C)
        np.testing.assert_allclose(geo.ego_cov_to_tangent(ego, C), J @ C @ J.T, atol=1e-8)
    covs = np.array(covs)
    batched = geo.ego_cov_to_tangent(egos, covs)
    np.testing.assert_allclose(batched, [geo.ego_cov_to_tangent(e, c) for e, c in zip(egos, covs)],
                               atol=1e-12)
    np.testing.assert_allclose(geo.ego_cov_to_tangent(torch.tensor(egos), torch.tensor(covs))
                               .numpy(), batched, atol=1e-12)


def test_pose_log_exp_interpolate_match_gtsam():
    rng = np.random.default_rng(11)
    a, b = random_poses(rng, 40), random_poses(rng, 40)
    a[:5, 2] = 0.0  # the small-angle branch
    s = rng.uniform(-0.5, 1.5, 40)
    log, interp = geo.pose_log(a), geo.pose_interpolate(a, b, s)
    for i in range(40):
        A, B = as_pose2(a[i]), as_pose2(b[i])
        np.testing.assert_allclose(log[i], gtsam.Pose2.Logmap(A), atol=1e-10)
        np.testing.assert_allclose(geo.pose_exp(log[i]), pose_vec(gtsam.Pose2.Expmap(log[i])),
                                   atol=1e-10)
        ref = A.compose(gtsam.Pose2.Expmap(s[i] * gtsam.Pose2.Logmap(A.between(B))))
        got = interp[i]
        np.testing.assert_allclose(got[:2], pose_vec(ref)[:2], atol=1e-9)
        assert abs(geo.wrap_angle(got[2] - ref.theta())) < 1e-10
    np.testing.assert_allclose(geo.pose_interpolate(a, b, np.zeros(40)), a, atol=1e-10)
    end = geo.pose_interpolate(a, b, np.ones(40))
    np.testing.assert_allclose(end[:, :2], b[:, :2], atol=1e-9)


def test_relative_to_next_matches_gtsam_and_the_numerical_jacobian():
    rng = np.random.default_rng(13)
    # a point and its covariance in camera t - 1's frame, into camera t's (= ego in t - 1's):
    # the point by gtsam's transformTo, the covariance J C J^T with J the central-difference
    # Jacobian of that map
    for _ in range(20):
        ego = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi, 1)])
        p = rng.uniform(-10, 10, 2)
        A = rng.normal(size=(2, 2))
        C = A @ A.T + 0.01 * np.eye(2)
        q, qc = geo.relative_to_next(ego, p, C)
        T = as_pose2(ego)
        np.testing.assert_allclose(q, T.transformTo(p), atol=1e-12)
        J = np.column_stack([(T.transformTo(p + d) - T.transformTo(p - d)) / 2e-6
                             for d in 1e-6 * np.eye(2)])
        np.testing.assert_allclose(qc, J @ C @ J.T, rtol=1e-6, atol=1e-9)


def test_poses_in_first_frame_against_gtsam():
    rng = np.random.default_rng(12)
    poses = np.c_[rng.normal(size=(6, 2)) * 3, rng.uniform(-3, 3, 6)]
    got = geo.poses_in_first_frame(poses)
    first = gtsam.Pose2(*poses[0])
    for p, g in zip(poses, got):
        q = first.between(gtsam.Pose2(*p))
        np.testing.assert_allclose([g[0], g[1]], [q.x(), q.y()], atol=1e-12)
        assert abs(geo.wrap_angle(g[2] - q.theta())) < 1e-12
    np.testing.assert_allclose(got[0], 0.0, atol=1e-15)
