"""The network-only (refine-off) covariances: first-order propagation against gtsam Marginals
on the equivalent tree-shaped graph, and the frame-0 back-projection covariance against
finite differences of the back-projection."""

import gtsam
import numpy as np
import torch

from factors import make_relative_position_factor
from hybrid_vb import geometry as geo
from hybrid_vb.model.rollout import compose_covariances, foot_cov


def spd(rng, d, s):
    A = rng.normal(0, s, (d, d))
    return A @ A.T + (0.1 * s) ** 2 * np.eye(d)


def test_composition_matches_gtsam_marginals():
    rng = np.random.default_rng(11)
    for _ in range(5):
        cam = np.r_[rng.uniform(-5, 5, 2), rng.uniform(-3, 3)]
        ego = np.r_[rng.normal(0.4, 0.1), rng.normal(0, 0.1), rng.normal(0, 0.2)]
        p_rel = rng.uniform(1, 8, 2)
        Cw = spd(rng, 3, 0.3)  # camera covariance, world axes
        Ce = spd(rng, 3, 0.1)  # ego covariance, its own (body) axes
        Cp = spd(rng, 2, 0.3)  # relative position covariance, camera axes
        new, pos = compose_covariances(torch.tensor(cam)[None], torch.tensor(Cw)[None],
                                       torch.tensor(ego)[None], torch.tensor(Ce)[None],
                                       torch.tensor(p_rel)[None, None], torch.tensor(Cp)[None,
                                                                                         None])
        # the same model as a graph: prior on x0 (body-frame covariance), between, relative
        B = np.eye(3)
        B[:2, :2] = geo.rot2(cam[2])
        g = gtsam.NonlinearFactorGraph()
        x0, x1, p = gtsam.symbol("x", 0), gtsam.symbol("x", 1), gtsam.symbol("p", 0)
        g.add(gtsam.PriorFactorPose2(x0, gtsam.Pose2(*cam),
                                     gtsam.noiseModel.Gaussian.Covariance(B.T @ Cw @ B)))
        Ct = geo.ego_cov_to_tangent(ego, Ce)  # the smoother's conversion for the factor
        g.add(gtsam.BetweenFactorPose2(x0, x1, gtsam.Pose2(*ego),
                                       gtsam.noiseModel.Gaussian.Covariance(Ct)))
        g.add(make_relative_position_factor(x0, p, p_rel, Cp))
        v = gtsam.Values()
        v.insert(x0, gtsam.Pose2(*cam))
        v.insert(x1, gtsam.Pose2(*cam).compose(gtsam.Pose2(*ego)))
        v.insert(p, gtsam.Pose2(*cam).transformFrom(p_rel))
        m = gtsam.Marginals(g, v)
        c1 = geo.pose_compose(cam, ego)
        np.testing.assert_allclose(new[0].numpy(), geo.rotate_cov_world(
            m.marginalCovariance(x1), c1[2]), rtol=1e-6, atol=1e-10)
        np.testing.assert_allclose(pos[0, 0].numpy(), m.marginalCovariance(p), rtol=1e-6,
                                   atol=1e-10)


def test_foot_covariance_is_the_first_order_propagation():
    K = np.array([[369.5, 0, 640], [0, 369.5, 360], [0, 0, 1.0]])
    rng = np.random.default_rng(12)
    for _ in range(10):
        rel = np.r_[rng.uniform(2, 15), rng.uniform(-4, 4)]
        box = geo.box_from_ground(rel, 1.7, 0.5, 1.6, K)
        u, v = 0.5 * (box[0] + box[2]), box[3]

        def backproject(u, v):
            a = K[1, 1] * 1.6 / (v - K[1, 2])
            return np.array([a, -(u - K[0, 2]) * a / K[0, 0]])
        eps = 1e-4
        J = np.column_stack([(backproject(u + eps, v) - backproject(u - eps, v)) / (2 * eps),
                             (backproject(u, v + eps) - backproject(u, v - eps)) / (2 * eps)])
        sigma = 1.3
        ref = sigma**2 * J @ J.T + 0.05**2 * np.eye(2)
        foot = torch.tensor(backproject(u, v))
        bearing = torch.tensor((u - K[0, 2]) / K[0, 0])
        C = foot_cov(foot, bearing, K[0, 0], K[1, 1], 1.6, sigma_px=sigma, floor=0.05)
        np.testing.assert_allclose(C.numpy(), ref, rtol=1e-6)
