"""The window smoother: covariances against a dense closed form, window = batch, gtsam
Marginals, cheirality, frames without boxes, failures that fall back."""

from dataclasses import replace
from pathlib import Path

import gtsam
import numpy as np
import pytest
import torch

from hybrid_vb import geometry as geo
from hybrid_vb import hybrid
from hybrid_vb.data import render as R
from hybrid_vb.model import ModelConfig, build_model
from hybrid_vb.smoother import (
    Prediction,
    SmootherConfig,
    SmootherFailure,
    WindowSmoother,
    pkey,
    xkey,
)

# ------------------------------------------------------------------ a linear-Gaussian case
# Yaw is pinned to zero (tight gauge and ego-yaw noise), so every factor is linear in the
# camera translations and the track positions: the smoother's marginals must equal the dense
# inverse of the information matrix of all factors so far (fixed-lag marginalisation is exact
# for a linear-Gaussian model).

T_LIN, N_LIN = 12, 3
S_EGO, S_REL, S_VEL, S_ACC, S_P0 = 0.05, 0.2, 0.1, 0.07, 0.3


def linear_problem(seed=0):
    rng = np.random.default_rng(seed)
    ego = np.column_stack([rng.normal(0.4, 0.05, T_LIN), rng.normal(0, 0.05, T_LIN),
                           np.zeros(T_LIN)])
    z_rel = rng.normal(0, 3, (T_LIN, N_LIN, 2))
    z_vel = rng.normal(0, 0.3, (T_LIN, N_LIN, 2))
    z0 = rng.normal(0, 3, (N_LIN, 2))
    return ego, z_rel, z_vel, z0


def linear_smoother(window, relin=None, leaving=None):
    """Online estimates per frame; ``leaving`` (a dict) gets ``{f: (t, estimate of f)}`` for
    each frame f read just before it is marginalised at time t (the fixed-lag smoothed one)."""
    ego, z_rel, z_vel, z0 = linear_problem()
    cfg = SmootherConfig(window=window, accel_sigma=S_ACC, relin_frames=relin, huber_k=None,
                         gauge_sigma=1e-7)
    sm = WindowSmoother(cfg, np.eye(3), 1.6)
    cov_ego = np.diag([S_EGO**2, S_EGO**2, 1e-14])
    out = []
    for t in range(T_LIN):
        if t == 0:
            sm.add_frame(0, np.zeros(3), {n: z0[n] for n in range(N_LIN)}, {}, {}, None,
                         cam_prior_cov=np.zeros((3, 3)))
            for n in range(N_LIN):
                sm.add_point_prior(0, n, z0[n], S_P0**2 * np.eye(2))
        else:
            pred = Prediction(ego=ego[t], ego_cov=cov_ego, pos=z_rel[t],
                              pos_cov=np.tile(S_REL**2 * np.eye(2), (N_LIN, 1, 1)),
                              vel=z_vel[t], vel_cov=np.tile(S_VEL**2 * np.eye(2), (N_LIN, 1, 1)),
                              active=np.ones(N_LIN, bool))
            prev = sm.pose(t - 1)
            sm.add_frame(t, prev + ego[t], {n: z_rel[t, n] + prev[:2] for n in range(N_LIN)},
                         {}, {}, pred)
        sm.optimize()
        out.append(sm.estimate(t))
        sm.freeze(t)
        if leaving is not None:
            for f in sm.frames():
                if f < t - window + 1:
                    leaving[f] = (t, sm.estimate(f))
        sm.marginalize_before(t - window + 1)
    if leaving is not None:
        for f in sm.frames():
            leaving.setdefault(f, (T_LIN - 1, sm.estimate(f)))
    return out


def dense_oracle(t_last, frame=None):
    """Mean and covariance of frame ``frame``'s (default ``t_last``) camera xy and tracks from
    all factors up to ``t_last``."""
    ego, z_rel, z_vel, z0 = linear_problem()
    nv = 2 * (t_last + 1) * (1 + N_LIN)

    def c(t):
        return slice(2 * t * (1 + N_LIN), 2 * t * (1 + N_LIN) + 2)

    def p(t, n):
        i = 2 * t * (1 + N_LIN) + 2 + 2 * n
        return slice(i, i + 2)

    rows, rhs = [], []

    def add(terms, b, sigma):
        A = np.zeros((2, nv))
        for sl, M in terms:
            A[:, sl] += M
        rows.append(A / sigma)
        rhs.append(np.asarray(b) / sigma)

    I2 = np.eye(2)
    add([(c(0), I2)], np.zeros(2), 1e-7)
    for n in range(N_LIN):
        add([(p(0, n), I2)], z0[n], S_P0)
    for t in range(1, t_last + 1):
        add([(c(t), I2), (c(t - 1), -I2)], ego[t, :2], S_EGO)
        for n in range(N_LIN):
            add([(p(t, n), I2), (c(t - 1), -I2)], z_rel[t, n], S_REL)
            add([(p(t, n), I2), (p(t - 1, n), -I2)], z_vel[t, n], S_VEL)
            if t >= 2:
                add([(p(t, n), I2), (p(t - 1, n), -2 * I2), (p(t - 2, n), I2)], np.zeros(2),
                    S_ACC)
    A, b = np.vstack(rows), np.concatenate(rhs)
    cov = np.linalg.inv(A.T @ A)
    mean = cov @ A.T @ b
    f = t_last if frame is None else frame
    return mean, cov, c(f), [p(f, n) for n in range(N_LIN)]


@pytest.mark.parametrize("window", [4, 20])
def test_linear_gaussian_marginals_equal_closed_form(window):
    ests = linear_smoother(window)
    for t in range(T_LIN):
        mean, cov, cs, ps = dense_oracle(t)
        est = ests[t]
        np.testing.assert_allclose(est.cam[:2], mean[cs], atol=1e-6)
        np.testing.assert_allclose(est.cam_cov[:2, :2], cov[cs, cs], rtol=1e-5, atol=1e-9)
        for n, sl in enumerate(ps):
            np.testing.assert_allclose(est.pos[n], mean[sl], atol=1e-6)
            np.testing.assert_allclose(est.pos_cov[n], cov[sl, sl], rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize("window", [3, 5])
def test_fixed_lag_smoothed_marginals_equal_closed_form(window):
    # frame f read as it leaves the window at t = f + window (the last window's frames at the
    # end) equals the dense solve of every factor up to t, read at frame f
    leaving = {}
    linear_smoother(window, leaving=leaving)
    assert sorted(leaving) == list(range(T_LIN))
    for f, (t, est) in leaving.items():
        assert t == min(f + window, T_LIN - 1)
        mean, cov, cs, ps = dense_oracle(t, frame=f)
        np.testing.assert_allclose(est.cam[:2], mean[cs], atol=1e-6)
        np.testing.assert_allclose(est.cam_cov[:2, :2], cov[cs, cs], rtol=1e-5, atol=1e-9)
        for n, sl in enumerate(ps):
            np.testing.assert_allclose(est.pos[n], mean[sl], atol=1e-6)
            np.testing.assert_allclose(est.pos_cov[n], cov[sl, sl], rtol=1e-5, atol=1e-9)
    # smoothing is at least as certain as filtering, strictly where later frames add factors
    online = linear_smoother(window)
    for f in range(T_LIN - 1):
        assert np.trace(leaving[f][1].cam_cov) < np.trace(online[f].cam_cov)


# ------------------------------------------------------------------ a rendered, nonlinear case


@pytest.fixture(scope="module")
def seq():
    for s in R.render_scene("students", "intra", "test", R.RenderConfig(condition="noisy"),
                            seed=2):
        if s.N >= 4 and s.T >= 12 and s.observed[:12].sum() >= 40:
            return s


def gt_predictions(seq, rng):
    """Noisy predictions made from the ground truth (a stand-in for the network's)."""
    cam = seq.gt_camera
    preds = [None]
    for t in range(1, seq.T):
        ego = geo.pose_between(cam[t - 1], cam[t]) + rng.normal(0, [0.05, 0.05, 0.01])
        rel = geo.transform_to(cam[t - 1], seq.gt_positions[t]) + rng.normal(0, 0.2, (seq.N, 2))
        vel = geo.transform_to(np.r_[0, 0, cam[t - 1, 2]],
                               seq.gt_positions[t] - seq.gt_positions[t - 1])
        active = seq.observed[t] & np.isfinite(rel[:, 0])
        preds.append(Prediction(ego=ego, ego_cov=np.diag([0.05, 0.05, 0.01]) ** 2,
                                pos=np.nan_to_num(rel), pos_cov=np.tile(0.04 * np.eye(2),
                                                                        (seq.N, 1, 1)),
                                vel=np.nan_to_num(vel) + rng.normal(0, 0.1, (seq.N, 2)),
                                vel_cov=np.tile(0.01 * np.eye(2), (seq.N, 1, 1)),
                                active=active))
    return preds


def run_window(seq, cfg, T=12, seed=0, hide=None, after=None):
    """``hide = (t, n)``: track n keeps its node at frame t but loses its box there;
    ``after(sm, t)`` is called right after each frame's solve (where the online run reads
    frame t's estimate)."""
    rng = np.random.default_rng(seed)
    preds = gt_predictions(seq, rng)
    cam0 = seq.gt_camera[0]
    sm = WindowSmoother(cfg, seq.intrinsics, seq.camera_height)
    inits = gtsam.Values()
    for t in range(T):
        boxes = {int(n): seq.boxes[t, n] for n in np.flatnonzero(seq.observed[t])
                 if hide is None or (t, int(n)) != tuple(hide)}
        heights = {n: 0.85 for n in boxes}
        if t == 0:
            pos = {n: geo.backproject_foot(b, seq.camera_height, seq.intrinsics)
                   for n, b in boxes.items()}
            sm.add_frame(0, np.zeros(3), pos, boxes, heights, None,
                         cam_prior_cov=np.zeros((3, 3)))
        else:
            p = preds[t]
            prev = sm.pose(t - 1)
            act = [int(n) for n in np.flatnonzero(p.active)]
            sm.add_frame(t, geo.pose_compose(prev, p.ego),
                         {n: geo.transform_from(prev, p.pos[n]) for n in act}, boxes, heights, p)
        for k in sm.values.keys():
            if not inits.exists(k):
                if gtsam.Symbol(k).chr() == ord("x"):
                    inits.insert(k, sm.values.atPose2(k))
                else:
                    inits.insert(k, sm.values.atPoint2(k))
        sm.optimize()
        if after is not None:
            after(sm, t)
        sm.freeze(t)
        sm.marginalize_before(t - cfg.window + 1)
    del cam0
    return sm, inits


def test_window_equals_batch_when_it_covers_the_sequence(seq):
    cfg = SmootherConfig(window=50, relin_frames=None, max_iters=30, step_tol=1e-10,
                         pixel_sigma=1.0)
    sm, inits = run_window(seq, cfg)
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-14)
    params.setMaxIterations(200)
    batch = gtsam.LevenbergMarquardtOptimizer(sm.graph(), inits, params).optimize()
    for t in sm.frames():
        b = batch.atPose2(xkey(t))
        np.testing.assert_allclose(sm.pose(t), [b.x(), b.y(), b.theta()], atol=1e-6)
        for n in sm.tracks[t]:
            np.testing.assert_allclose(sm.point(t, n), batch.atPoint2(pkey(t, n)), atol=1e-6)


def test_range_term_widens_seen_tracks_along_the_ray_by_the_foot_row_jacobian(seq):
    """``rel_range_px = a``, ``rel_seen_scale = m``: a track with a box at frame t has its
    relative covariance times m plus ``a^2 g g^T``, ``g`` the derivative of the foot's ground
    back-projection by its pixel row (central differences here, through
    geometry.project_point and backproject_at_height), and its world covariance ``a^2 g g^T``
    rotated into world axes more (no m; none with ``rel_range_world=False``); a track
    without a box, the camera and every estimate are untouched."""
    from hybrid_vb.smoother_solve import range_variance

    T = 10
    t = T - 1
    n_hid = int(np.flatnonzero(seq.observed[t])[0])
    base = SmootherConfig(window=6, relin_frames=None, pixel_sigma=1.0)
    a = 1.7
    plain, _ = run_window(seq, base, T=T, hide=(t, n_hid))
    m = 0.7  # rel_seen_scale: the seen tracks' relative covariance times m, then the term
    wide, _ = run_window(seq, replace(base, rel_range_px=a, rel_seen_scale=m), T=T,
                         hide=(t, n_hid))
    e0, e1 = plain.estimate(t), wide.estimate(t)
    np.testing.assert_array_equal(e1.cam, e0.cam)
    np.testing.assert_array_equal(e1.cam_cov, e0.cam_cov)
    c, s = np.cos(e1.cam[2]), np.sin(e1.cam[2])
    Rw = np.array([[c, -s], [s, c]])  # camera ground frame -> world
    h = seq.camera_height
    assert n_hid in e1.pos and len(e1.pos) >= 3
    for n in e1.pos:
        np.testing.assert_array_equal(e1.pos[n], e0.pos[n])
        if n == n_hid:
            np.testing.assert_array_equal(e1.rel_cov[n], e0.rel_cov[n])
            np.testing.assert_array_equal(e1.pos_cov[n], e0.pos_cov[n])
            continue
        rel = geo.transform_to(e1.cam, e1.pos[n])
        uv = geo.project_point(rel, 0.0, h, seq.intrinsics)
        d = 1e-3
        g = (geo.backproject_at_height(uv + [0, d], 0.0, h, seq.intrinsics)
             - geo.backproject_at_height(uv - [0, d], 0.0, h, seq.intrinsics)) / (2 * d)
        add = a ** 2 * np.outer(g, g)
        assert np.trace(add) > 1e-6  # the check is not vacuous
        np.testing.assert_allclose(e1.rel_cov[n] - m * e0.rel_cov[n], add, rtol=1e-5,
                                   atol=1e-12)
        np.testing.assert_allclose(e1.pos_cov[n] - e0.pos_cov[n], Rw @ add @ Rw.T, rtol=1e-5,
                                   atol=1e-12)
    # rel_range_world=False: the relative covariances as above, the world ones the graph's own
    rel_only, _ = run_window(seq, replace(base, rel_range_px=a, rel_seen_scale=m,
                                          rel_range_world=False), T=T, hide=(t, n_hid))
    e2 = rel_only.estimate(t)
    np.testing.assert_array_equal(e2.cam, e0.cam)
    for n in e2.pos:
        np.testing.assert_array_equal(e2.pos[n], e0.pos[n])
        np.testing.assert_array_equal(e2.pos_cov[n], e0.pos_cov[n])
        np.testing.assert_array_equal(e2.rel_cov[n], e1.rel_cov[n])
    # rel_unseen_scale = k: the track without a box at t has its relative covariance times k,
    # nothing else moves
    k = 2.5
    unseen, _ = run_window(seq, replace(base, rel_unseen_scale=k), T=T, hide=(t, n_hid))
    e3 = unseen.estimate(t)
    np.testing.assert_array_equal(e3.cam_cov, e0.cam_cov)
    for n in e3.pos:
        np.testing.assert_array_equal(e3.pos[n], e0.pos[n])
        np.testing.assert_array_equal(e3.pos_cov[n], e0.pos_cov[n])
        np.testing.assert_array_equal(e3.rel_cov[n], k * e0.rel_cov[n] if n == n_hid
                                      else e0.rel_cov[n])
    for bad in (0.0, float("nan")):
        with pytest.raises(ValueError, match="rel_unseen_scale"):
            WindowSmoother(replace(base, rel_unseen_scale=bad), seq.intrinsics, h)
    with pytest.raises(ValueError, match="rel_range_world"):
        WindowSmoother(replace(base, rel_range_world="no"), seq.intrinsics, h)
    # the closed form: a foot row moved by one px moves the point x^2 / (fy h) in depth
    np.testing.assert_allclose(range_variance([[4.0, 3.0]], 500.0, 1.6, 2.0)[0],
                               (2.0 * 5.0 * 4.0 / 800.0) ** 2 * np.outer([0.8, 0.6], [0.8, 0.6]))
    np.testing.assert_array_equal(range_variance([[0.0, 0.0]], 500.0, 1.6, 2.0), 0.0)
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="rel_range_px"):
            WindowSmoother(replace(base, rel_range_px=bad), seq.intrinsics, h)
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(ValueError, match="rel_seen_scale"):
            WindowSmoother(replace(base, rel_seen_scale=bad), seq.intrinsics, h)


def test_frozen_factors_stay_close_to_full_relinearisation(seq):
    exact, _ = run_window(seq, SmootherConfig(window=6, relin_frames=None, pixel_sigma=1.0))
    fast, _ = run_window(seq, SmootherConfig(window=6, relin_frames=3, pixel_sigma=1.0))
    t = exact.frames()[-1]
    assert np.linalg.norm(exact.pose(t)[:2] - fast.pose(t)[:2]) < 0.05
    for n in exact.tracks[t]:
        assert np.linalg.norm(exact.point(t, n) - fast.point(t, n)) < 0.1


def _transform_to_jacobian(pose: gtsam.Pose2, point) -> np.ndarray:
    """(2, 5): gtsam's own Jacobians of ``pose.transformTo(point)`` w.r.t. the pose's tangent
    and the point, side by side."""
    H1, H2 = np.zeros((2, 3), order="F"), np.zeros((2, 2), order="F")
    pose.transformTo(np.asarray(point, dtype=np.float64), H1, H2)
    return np.hstack([H1, H2])


def test_one_frame_window_covariances_against_closed_forms():
    """A window of one frame: a camera prior (world axes) at a seeded random pose and a point
    prior. The prior's body-frame noise must be J_w C J_w^T, J_w the central-difference
    Jacobian of gtsam's localCoordinates w.r.t. a world (x, y, yaw) perturbation; the joint
    marginal is then block diagonal, so est.cam_cov = C (+ gauge), est.pos_cov = the point's,
    and est.rel_cov = H J H^T with H from finite differences of transformTo (and gtsam's
    Jacobians agree with it)."""
    rng = np.random.default_rng(31)
    g = 1e-6
    for _ in range(10):
        pose = np.r_[rng.uniform(-10, 10, 2), rng.uniform(-np.pi, np.pi)]
        point = pose[:2] + rng.uniform(-8, 8, 2)
        A, B = rng.normal(size=(3, 3)), rng.normal(size=(2, 2))
        C, Cp = 0.1 * A @ A.T + 0.01 * np.eye(3), 0.2 * B @ B.T + 0.01 * np.eye(2)
        sm = WindowSmoother(SmootherConfig(gauge_sigma=g), np.eye(3), 1.6)
        sm.add_frame(0, pose, {0: point}, {}, {}, None, cam_prior_cov=C)
        sm.add_point_prior(0, 0, point, Cp)
        P, eps = gtsam.Pose2(*pose), 1e-6
        Jw = np.column_stack([(P.localCoordinates(gtsam.Pose2(*(pose + eps * e)))
                               - P.localCoordinates(gtsam.Pose2(*(pose - eps * e)))) / (2 * eps)
                              for e in np.eye(3)])
        (prior,) = [f.factor for f in sm.factors if isinstance(f.factor, gtsam.PriorFactorPose2)]
        body = Jw @ C @ Jw.T + g**2 * np.eye(3)
        np.testing.assert_allclose(prior.noiseModel().covariance(), body, rtol=1e-7, atol=1e-12)
        sm.optimize()
        est = sm.estimate(0)
        np.testing.assert_allclose(est.cam_cov, C + g**2 * np.eye(3), rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(est.pos_cov[0], Cp, rtol=1e-7, atol=1e-12)

        def rel(d):  # transformTo at the pose retracted by d[:3] (tangent), the point + d[3:]
            return P.retract(d[:3]).transformTo(point + d[3:])

        H = np.column_stack([(rel(eps * e) - rel(-eps * e)) / (2 * eps) for e in np.eye(5)])
        np.testing.assert_allclose(_transform_to_jacobian(P, point), H, atol=1e-7)
        J = np.zeros((5, 5))
        J[:3, :3], J[3:, 3:] = body, Cp
        np.testing.assert_allclose(est.rel_cov[0], H @ J @ H.T, rtol=1e-6, atol=1e-12)


def test_height_row_sigma_against_the_numerical_derivative_of_the_projected_row():
    """The row noise a height's uncertainty adds: std times |dv/dh|, dv/dh by central
    differences of the projected row (geometry.project_point of the point transformTo the
    camera) at seeded random poses and points; at depths under 0.5 m the derivative at 0.5 m;
    and add_frame puts hypot(pixel_sigma, that) on the row of the box's reprojection factor."""
    rng = np.random.default_rng(41)
    K = np.array([[480.0, 0.0, 320.0], [0.0, 510.0, 240.0], [0.0, 0.0, 1.0]])
    sm = WindowSmoother(SmootherConfig(huber_k=None, pixel_sigma=1.5), K, 1.6)

    def row(cam, p, h):
        return geo.project_point(geo.transform_to(cam, p), h, 1.6, K)[1]

    for i in range(12):
        cam = np.r_[rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi)]
        rel = np.r_[rng.uniform(0.1, 0.45) if i < 3 else rng.uniform(0.6, 15), rng.uniform(-3, 3)]
        p = geo.transform_from(cam, rel)
        h, std, e = rng.uniform(0.7, 1.0), rng.uniform(0.02, 0.2), 1e-5
        at = p if rel[0] >= 0.5 else geo.transform_from(cam, [0.5, rel[1]])  # the floor
        dvdh = (row(cam, at, h + e) - row(cam, at, h - e)) / (2 * e)
        want = np.hypot(1.5, std * dvdh)
        assert sm._height_row_sigma(1.5, std, cam, p) == pytest.approx(want, rel=1e-7)
    box = np.array([300.0, 150.0, 340.0, 330.0])
    for t, (cam, p) in enumerate([(np.zeros(3), np.array([4.0, 0.3])),
                                  (np.array([1.0, 2.0, 0.8]), np.array([2.0, 5.0]))]):
        rel = geo.transform_to(cam, p)
        win = WindowSmoother(SmootherConfig(huber_k=None, pixel_sigma=1.5), K, 1.6)
        win.add_frame(t, cam, {0: p}, {0: box}, {0: 0.85}, None, cam_prior_cov=np.zeros((3, 3)),
                      half_height_std={0: 0.1})
        (f,) = [f.factor for f in win.factors if len(f.factor.keys()) == 2]
        dvdh = (row(cam, p, 0.85 + 1e-5) - row(cam, p, 0.85 - 1e-5)) / 2e-5
        np.testing.assert_allclose(f.noiseModel().sigmas(), [1.5, np.hypot(1.5, 0.1 * dvdh)],
                                   rtol=1e-7)
        assert rel[0] > 0.5


def test_covariances_match_gtsam_marginals_in_world_axes(seq):
    # a looser gauge keeps the information matrix well conditioned for Marginals' Cholesky
    sm, _ = run_window(seq, SmootherConfig(window=6, relin_frames=None, pixel_sigma=1.0,
                                           gauge_sigma=1e-3))
    t = sm.frames()[-1]
    sm._bt = None  # linearise at the final values, as Marginals does
    est = sm.estimate(t)
    marg = gtsam.Marginals(sm.graph(), sm.values)
    body = marg.marginalCovariance(xkey(t))
    np.testing.assert_allclose(est.cam_cov, geo.rotate_cov_world(body, sm.pose(t)[2]),
                               rtol=1e-5, atol=1e-12)
    for n in sm.tracks[t]:
        np.testing.assert_allclose(est.pos_cov[n], marg.marginalCovariance(pkey(t, n)),
                                   rtol=1e-5, atol=1e-12)
        # relative covariance by first-order propagation of the joint marginal
        keys = gtsam.KeyVector([xkey(t), pkey(t, n)])
        J = marg.jointMarginalCovariance(keys).fullMatrix()
        H = _transform_to_jacobian(sm.values.atPose2(xkey(t)), sm.values.atPoint2(pkey(t, n)))
        np.testing.assert_allclose(est.rel_cov[n], H @ J @ H.T, rtol=1e-5, atol=1e-12)
    # the root-clique read-out of the smoother's own elimination gives the same (it is made at
    # the last Gauss-Newton linearisation point, hence the looser tolerance)
    sm.optimize()
    root = set(sm._bt.roots()[0].conditional().keys())
    assert sm._bt is not None and set(sm._bt_keys) <= root
    est2 = sm.estimate(t)
    np.testing.assert_allclose(est2.cam_cov, est.cam_cov, rtol=2e-2, atol=1e-8)
    for n in sm.tracks[t]:
        np.testing.assert_allclose(est2.pos_cov[n], est.pos_cov[n], rtol=2e-2, atol=1e-8)


def _reads_at(sm, t, values):
    """Frame t's covariances as ``gtsam.Marginals`` of the window's graph linearised at
    ``values`` give them, rotated and propagated at the values the window reports: camera
    (world axes), each track's world position, and its position relative to the camera,
    ``H J H^T`` with J the joint marginal of ``[x_t, p_tn]`` and H transformTo's Jacobian."""
    marg = gtsam.Marginals(sm.graph(), values)
    pose = sm.values.atPose2(xkey(t))
    cam = geo.rotate_cov_world(marg.marginalCovariance(xkey(t)), pose.theta())
    pos, rel = {}, {}
    for n in sm.tracks[t]:
        J = marg.jointMarginalCovariance(gtsam.KeyVector([xkey(t), pkey(t, n)])).fullMatrix()
        H = _transform_to_jacobian(pose, sm.values.atPoint2(pkey(t, n)))
        pos[n], rel[n] = J[3:, 3:], H @ J @ H.T
    return cam, pos, rel


def _max_rel_diff(est, reads) -> float:
    """The largest entry difference between ``est``'s covariances and ``reads``
    (:func:`_reads_at`), each over its matrix's largest entry."""
    cam, pos, rel = reads
    pairs = [(est.cam_cov, cam)] + [(est.pos_cov[n], pos[n]) for n in pos] + [
        (est.rel_cov[n], rel[n]) for n in rel]
    return max(float(np.abs(a - b).max() / np.abs(b).max()) for a, b in pairs)


def test_cov_at_final_reads_every_frame_at_the_values_it_reports(seq):
    """``cov_at_final=True``, with Huber's kernel and two Gauss-Newton iterations from the
    noisy start of the network-like predictions (the shipped solve: the last step is not
    small): on every frame the camera, position and relative covariances of ``estimate(t)``
    are those of ``gtsam.Marginals`` of the window at the values the estimate reports, to
    1e-8 of each matrix's scale (the default reads some frames before the last step:
    :func:`test_default_reads_the_root_clique_before_the_last_step_else_the_final_values`)."""
    cfg = SmootherConfig(cov_at_final=True)
    assert cfg.huber_k is not None and cfg.max_iters == 2
    steps = []

    def check(sm, t):
        est = sm.estimate(t)
        d = _max_rel_diff(est, _reads_at(sm, t, sm.values))
        assert d < 1e-8, (t, d)
        assert sm.cov_read == "final"
        steps.append(sm.last_step)

    run_window(seq, cfg, after=check)
    assert len(steps) == 12 and max(steps) > 0.02


def test_default_reads_the_root_clique_before_the_last_step_else_the_final_values(seq):
    """The default read (``cov_at_final=False``, the shipped one): where one root clique of
    the last elimination holds all of frame t's nodes (``cov_read == "root"``) the
    covariances are ``gtsam.Marginals`` at that elimination's linearisation point, the values
    before the last Gauss-Newton step (rotated and propagated at the reported values), else
    (``"final"``) at the reported values, each to 1e-8. Both happen in this run, and on a
    root-clique frame the two points' reads differ by more than 1e-2."""
    paths, gaps = {}, []

    def check(sm, t):
        est = sm.estimate(t)
        paths[t] = sm.cov_read
        at = sm._bt_at if sm.cov_read == "root" else sm.values
        d = _max_rel_diff(est, _reads_at(sm, t, at))
        assert d < 1e-8, (t, sm.cov_read, d)
        if sm.cov_read == "root":
            gaps.append(_max_rel_diff(est, _reads_at(sm, t, sm.values)))

    run_window(seq, SmootherConfig(), after=check)
    assert set(paths.values()) == {"root", "final"}, paths
    assert max(gaps) > 1e-2


def test_cov_at_final_is_off_by_default_and_in_checkpoints_without_it():
    """``cov_at_final`` is saved with the config (``to_dict``), False by default and where a
    checkpoint's calibration predates the field (the shipped one's), and must be a bool."""
    from hybrid_vb.estimator import smoother_calibration
    from hybrid_vb.model.checkpoint import load_checkpoint
    from hybrid_vb.smooth import DEFAULT_CHECKPOINT

    d = SmootherConfig().to_dict()
    assert d["cov_at_final"] is False
    assert SmootherConfig.from_dict({**d, "cov_at_final": True}).cov_at_final is True
    del d["cov_at_final"]
    assert SmootherConfig.from_dict(d).cov_at_final is False
    calib = load_checkpoint(DEFAULT_CHECKPOINT)[2]
    for protocol in ("rollout", "one-step"):
        stored = smoother_calibration(calib, protocol)
        assert "cov_at_final" not in stored
        assert SmootherConfig.from_dict(stored).cov_at_final is False
    with pytest.raises(ValueError, match="cov_at_final"):
        WindowSmoother(SmootherConfig(cov_at_final="yes"), np.eye(3), 1.6)


def test_point_behind_the_camera_stays_finite(seq):
    cfg = SmootherConfig(window=5, pixel_sigma=1.0)
    sm = WindowSmoother(cfg, seq.intrinsics, seq.camera_height)
    box = np.array([600.0, 300.0, 640.0, 420.0])
    # initial value 3 m behind the camera: the guard keeps error and Jacobians finite
    sm.add_frame(0, np.zeros(3), {0: np.array([-3.0, 0.5])}, {0: box}, {0: 0.85}, None,
                 cam_prior_cov=np.zeros((3, 3)))
    sm.optimize()
    est = sm.estimate(0)
    assert np.isfinite(est.pos[0]).all() and np.isfinite(est.pos_cov[0]).all()
    assert est.pos[0][0] > 0  # pulled in front of the camera


def test_indeterminate_system_raises_smoother_failure():
    sm = WindowSmoother(SmootherConfig(), np.eye(3), 1.6)
    # a track node with no factor at all: the linear system is singular
    sm.add_frame(0, np.zeros(3), {0: np.array([3.0, 0.0])}, {}, {}, None,
                 cam_prior_cov=np.zeros((3, 3)))
    with pytest.raises(SmootherFailure):
        sm.optimize()
        sm.estimate(0)


# ------------------------------------------------------------------ the hybrid loop


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return build_model(ModelConfig()).eval()


def short(seq, T=10):
    s = type(seq)(**{**seq.__dict__})
    s.boxes = seq.boxes[:T].copy()
    s.gt_camera = seq.gt_camera[:T].copy()
    s.gt_positions = seq.gt_positions[:T].copy()
    s.frame_ids = None
    return s


def test_rollout_reads_no_ground_truth_and_handles_a_frame_without_boxes(model, seq):
    s = short(seq)
    s.boxes[4] = np.nan  # frame 4: nobody seen
    cfg = SmootherConfig(pixel_sigma=1.0, drift_sigma=0.05)
    a = hybrid.run_rollout(model, s, cfg)
    b = hybrid.run_rollout(model, s.without_ground_truth(), cfg)
    np.testing.assert_array_equal(a.camera, b.camera)
    assert np.isfinite(a.camera).all() and np.isfinite(a.camera_cov).all()
    obs = s.observed
    assert np.isfinite(a.positions[obs]).all()
    assert not a.refine_failed.any()


@pytest.mark.parametrize("corr", [0.0, 0.3, 1.0])
def test_within_frame_correlation_widens_the_learned_priors(seq, corr):
    # two frames, every track in both: each relative-position and velocity factor of frame 1
    # is widened by 1 + corr (N - 1); at the same values its error shrinks by that factor
    rng = np.random.default_rng(3)
    preds = gt_predictions(seq, rng)
    both = [int(n) for n in np.flatnonzero(seq.observed[0] & preds[1].active)]
    assert len(both) >= 3
    errs = {}
    for c in (0.0, corr):
        cfg = SmootherConfig(pixel_sigma=1.0, rel_corr=c, vel_corr=c)
        sm = WindowSmoother(cfg, seq.intrinsics, seq.camera_height)
        p0 = {n: geo.backproject_foot(seq.boxes[0, n], seq.camera_height, seq.intrinsics)
              for n in both}
        sm.add_frame(0, np.zeros(3), p0, {}, {}, None, cam_prior_cov=np.zeros((3, 3)))
        pred = preds[1]
        pred.active = np.isin(np.arange(seq.N), both)
        sm.add_frame(1, pred.ego, {n: geo.transform_from(np.zeros(3), pred.pos[n]) + 0.3
                                   for n in both}, {}, {}, pred)
        kinds = {2: "rel", 3: "vel"}
        errs[c] = {(kinds[len(f.factor.keys())], tuple(f.factor.keys())):
                   f.factor.error(sm.values) for f in sm.factors
                   if f.frames == (0, 1) and f.live and len(f.factor.keys()) in kinds}
    k = 1.0 + corr * (len(both) - 1)
    assert {key[0] for key in errs[0.0]} == {"rel", "vel"}
    assert len(errs[0.0]) == 2 * len(both)
    for key, e in errs[0.0].items():
        assert e > 0
        assert errs[corr][key] == pytest.approx(e / k, rel=1e-9)
    with pytest.raises(ValueError, match="vel_corr"):
        WindowSmoother(SmootherConfig(vel_corr=1.5), seq.intrinsics, seq.camera_height)


def test_smoothed_covariances_are_extra_and_consistent(model, seq):
    s = short(seq)
    cfg = SmootherConfig(pixel_sigma=1.0, drift_sigma=0.05, window=4)
    a = hybrid.run_rollout(model, s, cfg)
    b = hybrid.run_rollout(model, s, cfg, smoothed_cov=True)
    # asking for the covariances changes no estimate
    np.testing.assert_array_equal(a.camera, b.camera)
    np.testing.assert_array_equal(a.smoothed_camera, b.smoothed_camera)
    np.testing.assert_array_equal(a.smoothed_positions, b.smoothed_positions)
    assert np.isnan(a.smoothed_camera_cov).all()
    has = np.isfinite(b.smoothed_positions[..., 0])
    assert has[s.observed].all() and np.isfinite(b.smoothed_positions_cov[has]).all()
    assert np.isfinite(b.smoothed_camera_cov).all()
    np.linalg.cholesky(b.smoothed_positions_cov[has])  # positive definite
    # the newest frame is read from the same graph by both (drift term included); the online
    # read-out is made at the last Gauss-Newton linearisation point, hence the tolerance
    T = s.T - 1
    np.testing.assert_allclose(b.smoothed_camera_cov[T], b.camera_cov[T], rtol=2e-2, atol=1e-6)
    for n in np.flatnonzero(has[T]):
        np.testing.assert_allclose(b.smoothed_positions_cov[T, n], b.positions_cov[T, n],
                                   rtol=2e-2, atol=1e-6)
    # earlier frames: later boxes can only add information
    for t in range(1, T - cfg.window):
        assert np.trace(b.smoothed_camera_cov[t]) <= np.trace(b.camera_cov[t]) * (1 + 1e-6)


def fail_window_at(monkeypatch, frame: int) -> None:
    """Make the window's optimisation raise on the frame ``frame``."""
    orig = WindowSmoother.optimize

    def failing(self):
        if max(self.tracks) == frame:
            raise SmootherFailure("forced for the test")
        return orig(self)

    monkeypatch.setattr(WindowSmoother, "optimize", failing)


def test_forced_failure_falls_back_and_the_run_completes(model, seq, monkeypatch):
    s = short(seq)
    fail_window_at(monkeypatch, 5)
    run = hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0), smoothed_cov=True)
    assert run.refine_failed.tolist() == [t == 5 for t in range(s.T)]
    assert np.isfinite(run.camera).all()
    assert np.isfinite(run.positions[s.observed]).all()
    # the smoothed estimate covers every frame too, across the restart
    assert np.isfinite(run.smoothed_camera).all() and np.isfinite(run.smoothed_camera_cov).all()
    assert np.isfinite(run.smoothed_positions[s.observed]).all()


@pytest.mark.parametrize("odometry", [False, True])
def test_restart_continues_from_the_refined_estimate(model, seq, monkeypatch, odometry):
    # feedback="network": the network's rollout drifts away from the refined estimate; a
    # frame whose smoother fails takes the network's step (or the odometry's reading) from
    # the refined estimate of t - 1, its tracks moved with it, not the rollout's own pose
    from dataclasses import replace

    from hybrid_vb.data.odometry import OdometryConfig, with_odometry
    from hybrid_vb.model.rollout import rollout_sequences

    s = short(seq)
    if odometry:
        s = with_odometry(s, OdometryConfig(kind="wheel"), 11)
    fail_window_at(monkeypatch, 5)
    cfg = replace(SmootherConfig(pixel_sigma=1.0), feedback="network")
    run = hybrid.run_rollout(model, s, cfg)
    raw = rollout_sequences(model, [s])[0]
    assert run.refine_failed.tolist() == [t == 5 for t in range(s.T)]
    step = s.odometry[4] if odometry else geo.pose_between(raw["camera"][4], raw["camera"][5])
    np.testing.assert_allclose(run.camera[5], geo.pose_compose(run.camera[4], step), atol=1e-6)
    assert np.abs(run.camera[5, :2] - raw["camera"][5, :2]).max() > 1e-3  # not the rollout's
    for n in np.flatnonzero(np.isfinite(run.positions[5, :, 0])):
        rel = geo.transform_to(raw["camera"][4], raw["positions"][5, n])
        np.testing.assert_allclose(run.positions[5, n], geo.transform_from(run.camera[4], rel),
                                   atol=1e-6)
    assert np.isfinite(run.camera).all()


def test_non_finite_network_output_falls_back(model, seq, monkeypatch):
    from hybrid_vb.model.rollout import Engine

    s = short(seq)
    orig = Engine.predict

    def broken(self, t, state):
        out = orig(self, t, state)
        if t == 3:
            out = dict(out)
            out["ego"] = out["ego"] * float("nan")
        return out

    monkeypatch.setattr(Engine, "predict", broken)
    run = hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0))
    assert run.refine_failed[3] and run.refine_failed.sum() == 1
    assert np.isfinite(run.camera[4:]).all()


def test_one_step_refine_runs_and_keeps_frame_zero(model, seq):
    s = short(seq)
    run = hybrid.run_one_step(model, s, SmootherConfig(pixel_sigma=1.0))
    np.testing.assert_allclose(run.camera[0], 0)
    assert np.isfinite(run.camera).all()
    assert np.isfinite(run.positions[s.observed]).all()


def test_drift_covariance_adds_t_sigma_squared_and_leaves_the_estimate(model, seq):
    s = short(seq)
    base = hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0))
    sig = 0.07
    drift = hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0, drift_sigma=sig))
    np.testing.assert_array_equal(drift.camera, base.camera)
    np.testing.assert_array_equal(drift.positions, base.positions)
    for t in range(s.T):
        add = (t * sig) ** 2 * np.eye(2)
        np.testing.assert_allclose(drift.camera_cov[t, :2, :2], base.camera_cov[t, :2, :2] + add)
        ok = np.isfinite(base.positions_cov[t, :, 0, 0])
        np.testing.assert_allclose(drift.positions_cov[t, ok], base.positions_cov[t, ok] + add)


def test_network_drift_ramp_adds_the_summed_ego_std_squared(model, seq):
    # drift_mode="network": frame t's covariances grow by (sigma S_t)^2 I, S_t the planar std
    # sqrt(var_x + var_y) of the network's ego-motion summed over steps 1..t, computed here
    # from the predictions the run reports; online, fixed-lag and batch, estimate untouched
    from hybrid_vb.records import drift_variance, ego_step_std

    s = short(seq)
    sig = 0.8
    for kind in ("smoothed", "batch"):
        preds = {}
        base = hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0),
                                  smoothed_cov=kind == "smoothed", batch=kind == "batch")
        cfg = SmootherConfig(pixel_sigma=1.0, drift_sigma=sig, drift_mode="network")
        drift = hybrid.run_rollout(model, s, cfg, smoothed_cov=kind == "smoothed",
                                   batch=kind == "batch",
                                   on_prediction=lambda t, p: preds.__setitem__(t, p.ego_cov))
        assert sorted(preds) == list(range(1, s.T))
        S = np.cumsum([0.0] + [np.sqrt(preds[t][0, 0] + preds[t][1, 1]) for t in range(1, s.T)])
        np.testing.assert_allclose(drift.ego_std_sum, S, rtol=1e-12)
        np.testing.assert_allclose(S[1:] - S[:-1],
                                   [ego_step_std(preds[t]) for t in range(1, s.T)])
        for a, b in (("camera", "positions"), ("smoothed_camera", "smoothed_positions")):
            np.testing.assert_array_equal(getattr(drift, a), getattr(base, a))
            np.testing.assert_array_equal(getattr(drift, b), getattr(base, b))
        for t in range(s.T):
            add = (sig * S[t]) ** 2 * np.eye(2)
            assert drift_variance(cfg, t, S[t]) == pytest.approx((sig * S[t]) ** 2)
            for c in ("camera_cov", "smoothed_camera_cov"):
                np.testing.assert_allclose(getattr(drift, c)[t, :2, :2],
                                           getattr(base, c)[t, :2, :2] + add, rtol=1e-10)
            for c in ("positions_cov", "smoothed_positions_cov"):
                ok = np.isfinite(getattr(base, c)[t, :, 0, 0])
                assert ok.any()
                np.testing.assert_allclose(getattr(drift, c)[t, ok],
                                           getattr(base, c)[t, ok] + add, rtol=1e-10)
        # the run reports the term it added (online, and fixed-lag or batch), and the result
        # carries it: a covariance minus it is the graph's own marginal (the run without)
        np.testing.assert_allclose(drift.drift_var, (sig * S) ** 2, rtol=1e-12)
        np.testing.assert_allclose(drift.smoothed_drift_var, (sig * S) ** 2, rtol=1e-12)
        np.testing.assert_array_equal(base.drift_var, 0.0)
        raw = {"camera": base.camera, "positions": base.positions,
               "camera_cov": base.camera_cov, "positions_cov": base.positions_cov}
        res = hybrid.to_result(s, drift, raw, "rollout", kind)
        d = res.extras["drift_variance"]
        np.testing.assert_allclose(d, (sig * S) ** 2, rtol=1e-12)
        np.testing.assert_allclose(res.camera_cov[:, :2, :2] - d[:, None, None] * np.eye(2),
                                   base.smoothed_camera_cov[:, :2, :2], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(res.extras["online_drift_variance"], (sig * S) ** 2)


def test_ego_step_std_is_rotation_invariant_and_the_network_ramp_needs_its_clock():
    from hybrid_vb.records import drift_variance, ego_step_std

    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))
    C = A @ A.T + 0.1 * np.eye(3)
    R = np.eye(3)
    R[:2, :2] = geo.rot2(0.7)
    assert ego_step_std(R @ C @ R.T) == pytest.approx(ego_step_std(C))
    assert ego_step_std(C) == pytest.approx(np.sqrt(C[0, 0] + C[1, 1]))
    cfg = SmootherConfig(drift_sigma=0.5, drift_mode="network")
    with pytest.raises(ValueError, match="frame 4"):
        drift_variance(cfg, 4)
    assert drift_variance(SmootherConfig(drift_sigma=0.5), 4) == pytest.approx(4.0)
    assert drift_variance(SmootherConfig(drift_sigma=None, drift_mode="network"), 4, 1.0) == 0
    # with full odometry the ramp is the odometry's own, per step, whatever the mode
    odo = cfg.with_full_odometry()
    assert (odo.drift_mode, odo.drift_sigma) == ("covariance", cfg.odometry_drift_sigma)


def test_drift_clock_sums_step_stds_carries_the_last_and_forgets_old_frames():
    from hybrid_vb.records import DriftClock

    c = DriftClock(keep=3)
    covs = [np.diag([0.09, 0.16, 0.01]), np.diag([0.01, 0.0, 0.5])]
    assert c.tick(0, covs[0]) == 0.0  # frame 0 has no step
    assert c.tick(1, covs[0]) == pytest.approx(0.5)
    assert c.tick(2, covs[1]) == pytest.approx(0.6)
    assert c.tick(3, None) == pytest.approx(0.7)  # no prediction: the last step's std again
    assert c.tick(4, np.full((3, 3), np.nan)) == pytest.approx(0.8)
    assert c.get(4) == pytest.approx(0.8) and c.get(1) == pytest.approx(0.5)
    c.tick(5, covs[1])
    assert c.get(1) is None and c.get(2) == pytest.approx(0.6)  # kept: 3 frames behind
    everything = DriftClock()
    for t in range(50):
        everything.tick(t, covs[0])
    assert everything.get(1) == pytest.approx(0.5)
    assert everything.get(49) == pytest.approx(49 * 0.5)


def test_drift_variable_in_the_graph_runs_and_widens_covariances(model, seq):
    s = short(seq)
    base = hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0))
    g = hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0, drift_sigma=0.1,
                                                     drift_mode="graph"))
    assert not g.refine_failed.any() and np.isfinite(g.camera).all()
    last = s.T - 1
    assert np.trace(g.camera_cov[last, :2, :2]) > 2 * np.trace(base.camera_cov[last, :2, :2])


def _network_rollout_predictions(model, s):
    """The network's predictions in a plain rollout (its own state fed back), frame by frame."""
    eng = hybrid.Engine(model, [s], False)
    st = eng.initial_state()
    preds = {}
    with torch.no_grad():
        for t in range(1, s.T):
            out = eng.predict(t, st)
            preds[t] = hybrid._prediction(out, s.N)
            st = eng.update(t, st, out)
    return preds


def _spy(monkeypatch):
    """Records the filtered camera of each frame and the camera state the network reads."""
    filtered, read = {}, {}
    rec, predict = hybrid._record, hybrid.Engine.predict

    def record(run, t, cam, *a):
        filtered[t] = np.array(cam, dtype=np.float64)
        rec(run, t, cam, *a)

    def spy_predict(self, t, state):
        read[t] = state.cam[0].double().numpy().copy()
        return predict(self, t, state)

    monkeypatch.setattr(hybrid, "_record", record)
    monkeypatch.setattr(hybrid.Engine, "predict", spy_predict)
    return filtered, read


def test_feedback_refined_feeds_the_smoother_estimate_to_the_network(model, seq, monkeypatch):
    s = short(seq)
    plain = _network_rollout_predictions(model, s)
    filtered, read = _spy(monkeypatch)
    preds = {}
    hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0, feedback="refined"),
                       on_prediction=lambda t, p: preds.__setitem__(t, p))
    for t in range(1, s.T):  # the network read frame t-1's refined (filtered) camera
        np.testing.assert_allclose(read[t], filtered[t - 1], atol=1e-6)
    assert any(not np.allclose(preds[t].ego, plain[t].ego, atol=1e-6) for t in range(2, s.T))


def test_feedback_network_leaves_the_network_rollout_unchanged(model, seq, monkeypatch):
    s = short(seq)
    plain = _network_rollout_predictions(model, s)
    filtered, read = _spy(monkeypatch)
    preds = {}
    run = hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0, feedback="network"),
                             on_prediction=lambda t, p: preds.__setitem__(t, p))
    for t in range(1, s.T):
        np.testing.assert_allclose(preds[t].ego, plain[t].ego, atol=1e-6)
        np.testing.assert_allclose(preds[t].pos[preds[t].active],
                                   plain[t].pos[plain[t].active], atol=1e-6)
    # the smoother still refines: its cameras are not the network's composition
    assert any(not np.allclose(filtered[t], read[t + 1], atol=1e-6) for t in range(1, s.T - 1))
    assert not run.refine_failed.any()


def test_unknown_smoother_mode_is_a_clear_error():
    with pytest.raises(ValueError, match="feedback"):
        WindowSmoother(SmootherConfig(feedback="both"), np.eye(3), 1.6)


def test_one_step_covariance_scale_multiplies_covariances_and_leaves_the_estimate(model, seq):
    s = short(seq)
    base = hybrid.run_one_step(model, s, SmootherConfig(pixel_sigma=1.0))
    k = 3.7
    scaled = hybrid.run_one_step(model, s, SmootherConfig(pixel_sigma=1.0, cov_scale=k))
    np.testing.assert_array_equal(scaled.camera, base.camera)
    np.testing.assert_array_equal(scaled.positions, base.positions)
    np.testing.assert_allclose(scaled.camera_cov[1:], k * base.camera_cov[1:])
    ok = np.isfinite(base.positions_cov[1:, :, 0, 0])
    np.testing.assert_allclose(scaled.positions_cov[1:][ok], k * base.positions_cov[1:][ok])
    assert ok.any()


def test_camera_constant_velocity_prior_smooths_the_camera_motion(model, seq):
    s = short(seq)
    free = hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0))
    tight = hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0,
                                                        cam_accel_sigma=(1e-3, 1e-3, 1e-3)))
    assert not tight.refine_failed.any() and np.isfinite(tight.camera).all()

    def change(cam):  # step-to-step change of the camera's motion
        steps = np.array([geo.pose_between(cam[t - 1], cam[t]) for t in range(1, len(cam))])
        return np.abs(np.diff(steps, axis=0)).max()

    # the window's smoothed trajectory obeys the prior (the online one is each frame's own)
    assert change(tight.smoothed_camera) < 0.1 * change(free.smoothed_camera)


@pytest.mark.parametrize("boxes_seen", [False, True])
def test_ego_scale_empty_widens_the_ego_prior_only_where_nobody_is_seen(boxes_seen):
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    pred = Prediction(ego=np.array([0.4, 0.0, 0.02]), ego_cov=np.diag([0.01, 0.004, 0.001]),
                      pos=np.array([[5.0, 0.5]]), pos_cov=np.eye(2)[None] * 0.1,
                      vel=np.zeros((1, 2)), vel_cov=np.eye(2)[None] * 0.1,
                      active=np.array([boxes_seen]))
    box = {0: np.array([300.0, 180.0, 330.0, 300.0])}

    def ego_cov(scale):
        sm = WindowSmoother(SmootherConfig(ego_scale_empty=scale), K, 1.6)
        sm.add_frame(0, np.zeros(3), {0: np.array([5.0, 0.5])}, box, {0: 0.85}, None,
                     cam_prior_cov=np.zeros((3, 3)))
        pos = {0: np.array([5.4, 0.5])} if boxes_seen else {}
        sm.add_frame(1, np.array([0.4, 0.0, 0.02]), pos, box if boxes_seen else {},
                     {0: 0.85}, pred)
        (f,) = [f.factor for f in sm.factors if f.frames == (0, 1)
                and isinstance(f.factor, gtsam.BetweenFactorPose2)]
        return f.noiseModel().covariance()

    np.testing.assert_allclose(ego_cov(9.0), (1.0 if boxes_seen else 9.0) * ego_cov(1.0),
                               rtol=1e-9, atol=1e-15)
    # per axis [dx, dy, dyaw]: C -> D C D with D = diag(sqrt(scale)) on an empty frame
    # (of the plain vector, then converted to the Pose2 tangent like every ego-motion factor)
    D = np.diag(np.sqrt([4.0, 1.0, 9.0])) if not boxes_seen else np.eye(3)
    np.testing.assert_allclose(ego_cov((4.0, 1.0, 9.0)),
                               geo.ego_cov_to_tangent(pred.ego, D @ pred.ego_cov @ D),
                               rtol=1e-9, atol=1e-15)


def test_relative_covariances_are_the_windows_and_carry_no_drift(model, seq, monkeypatch):
    # each track's covariance relative to its frame's camera (result key rel_positions_cov):
    # the online estimate's est.rel_cov (tested against gtsam.Marginals above), in the file's
    # columns; rel_positions = the track in that camera's ground frame; no drift term in it
    s = short(seq)
    seen = {}
    real = WindowSmoother.estimate

    def spy(self, t):
        e = real(self, t)
        seen[t] = e
        return e

    monkeypatch.setattr(WindowSmoother, "estimate", spy)
    cfg = SmootherConfig(pixel_sigma=1.0, drift_sigma=0.8, drift_mode="network")
    run = hybrid.run_rollout(model, s, cfg)
    monkeypatch.setattr(WindowSmoother, "estimate", real)
    bare = hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0))
    np.testing.assert_allclose(run.rel_positions_cov, bare.rel_positions_cov, rtol=1e-9,
                               atol=1e-15, equal_nan=True)
    for t, e in seen.items():
        for n, c in e.rel_cov.items():
            np.testing.assert_allclose(run.rel_positions_cov[t, n], c, rtol=1e-12)
    raw = {"camera": run.camera, "positions": run.positions, "camera_cov": run.camera_cov,
           "positions_cov": run.positions_cov}
    res = hybrid.to_result(s, run, raw, "rollout")
    rc, rp = res.extras["rel_positions_cov"], res.extras["rel_positions"]
    ok = np.isfinite(rc[..., 0, 0])
    assert ok.sum() > 10 and np.array_equal(ok, np.isfinite(res.positions[..., 0]))
    assert (np.linalg.eigvalsh(rc[ok]).min(-1) > 0).all()
    for t, n in zip(*np.nonzero(ok)):
        np.testing.assert_allclose(rp[t, n], geo.transform_to(res.camera[t], res.positions[t, n]))
    # far smaller than the world covariances, which carry the drift (about 1 m here)
    assert np.median(np.trace(rc[ok], axis1=-2, axis2=-1)) < 0.1 * np.median(
        np.trace(res.positions_cov[ok], axis1=-2, axis2=-1))
    # a fixed-lag smoothed or batch result carries its own: the reads' joint marginals (the
    # batch's from gtsam.Marginals of the whole graph, checked here against a fresh one)
    from hybrid_vb.batch import BatchSmoother

    got = {}
    real_b = BatchSmoother.estimate

    def spy_b(self, t):
        e = real_b(self, t)
        got[t] = (e, self)
        return e

    monkeypatch.setattr(BatchSmoother, "estimate", spy_b)
    # the graph's own marginals: without the widening of tracks out of view (test_batch.py)
    bt = hybrid.run_rollout(model, s, replace(cfg, batch_unseen_sigma=None), batch=True)
    monkeypatch.setattr(BatchSmoother, "estimate", real_b)
    rb = hybrid.to_result(s, bt, raw, "rollout", "batch")
    assert not bool(rb.extras["batch_failed"])
    rcb = rb.extras["rel_positions_cov"]
    assert np.array_equal(np.isfinite(rcb[..., 0, 0]), np.isfinite(rb.positions[..., 0]))
    e, bsm = got[max(got)]
    marg = gtsam.Marginals(bsm.graph(), bsm.values)
    t = max(got)
    for n, c in e.rel_cov.items():
        np.testing.assert_allclose(rcb[t, n], c, rtol=1e-12)
        J = marg.jointMarginalCovariance(gtsam.KeyVector([xkey(t), pkey(t, n)])).fullMatrix()
        H = _transform_to_jacobian(bsm.values.atPose2(xkey(t)), bsm.values.atPoint2(pkey(t, n)))
        np.testing.assert_allclose(c, H @ J @ H.T, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(rb.extras["rel_positions"][t, n],
                                   geo.transform_to(rb.camera[t], rb.positions[t, n]))
    sm = hybrid.run_rollout(model, s, cfg, smoothed_cov=True)
    rs = hybrid.to_result(s, sm, raw, "rollout", "smoothed").extras["rel_positions_cov"]
    ok = np.isfinite(rs[..., 0, 0])
    assert ok.sum() > 10 and (np.linalg.eigvalsh(rs[ok]).min(-1) > 0).all()
    assert not np.allclose(rs[ok], rc[ok])  # the smoothed reads' own, not the online ones


def _rel_cov_by_marginals(sm, f, n):
    """Track n's covariance relative to camera f from gtsam.Marginals of the window's graph at
    its values: H J H^T, J the joint marginal of (x_f, p_f,n) and H gtsam's own Jacobians of
    Pose2.transformTo."""
    marg = gtsam.Marginals(sm.graph(), sm.values)
    J = marg.jointMarginalCovariance(gtsam.KeyVector([xkey(f), pkey(f, n)])).fullMatrix()
    H = _transform_to_jacobian(sm.values.atPose2(xkey(f)), sm.values.atPoint2(pkey(f, n)))
    return H @ J @ H.T


def test_smoothed_relative_covariances_match_gtsam_marginals_at_read_time(model, seq,
                                                                         monkeypatch):
    """rel_positions_cov of the fixed-lag smoothed estimate: each frame's, as it leaves the
    window, equals gtsam.Marginals of the window's graph at that moment (H J H^T with gtsam's
    transformTo Jacobians), in the result file's columns."""
    from hybrid_vb import online

    s = short(seq)
    want = {}
    real = online.window_reads

    def spy(sm, frames, tracks, clock, covariances):
        if covariances:
            for f in frames:
                for m in sm.tracks[f]:
                    want[(f, tracks.slot_of[m])] = _rel_cov_by_marginals(sm, f, m)
        return real(sm, frames, tracks, clock, covariances)

    monkeypatch.setattr(online, "window_reads", spy)
    cfg = SmootherConfig(pixel_sigma=1.0, drift_sigma=0.8, drift_mode="network", window=4,
                         gauge_sigma=1e-3)
    run = hybrid.run_rollout(model, s, cfg, smoothed_cov=True)
    assert not run.refine_failed.any()
    raw = {"camera": run.camera, "positions": run.positions, "camera_cov": run.camera_cov,
           "positions_cov": run.positions_cov}
    res = hybrid.to_result(s, run, raw, "rollout", "smoothed")
    rs, online_rc = res.extras["rel_positions_cov"], run.rel_positions_cov
    assert len(want) > 20 and {f for f, _ in want} == set(range(s.T))
    assert set(want) == set(zip(*np.nonzero(np.isfinite(rs[..., 0, 0]))))
    for (f, n), c in want.items():
        np.testing.assert_allclose(rs[f, n], c, rtol=1e-6, atol=1e-12, err_msg=f"{(f, n)}")
    # the last frame is read in the same window as its online estimate; the older ones later
    assert not np.allclose(rs[:-1][np.isfinite(rs[:-1])], online_rc[:-1][np.isfinite(rs[:-1])])


def test_odometry_window_covariances_match_gtsam_marginals(model, monkeypatch):
    """A window with odometry factors (examples/students_wheel.npz, 7 frames; two steps
    yaw-only: gyro rows) and the yaw-bias variable: at every frame, the reported camera,
    track and relative covariances against gtsam.Marginals of the window's own graph at its
    values (the root-clique read-out of the last elimination, and a dedicated elimination at
    the final values)."""
    from hybrid_vb.sequence import load_sequence
    from hybrid_vb.smoother import bkey

    seq = load_sequence(Path(__file__).resolve().parents[1] / "examples" / "students_wheel.npz")
    seq = seq.first_frames(7)
    seq.odometry[[2, 4], :2] = np.nan  # the steps 2 -> 3 and 4 -> 5: a gyroscope's reading
    seen = {}
    real = WindowSmoother.estimate

    def spy(self, t):  # records only: the run catches what is raised in here
        est = real(self, t)
        if t == max(self.tracks):
            bt, self._bt = self._bt, None
            fresh = real(self, t)  # a dedicated elimination at the current values
            self._bt = bt
            marg = gtsam.Marginals(self.graph(), self.values)
            X = self.values.atPose2(xkey(t))
            want = {"cam": geo.rotate_cov_world(marg.marginalCovariance(xkey(t)), X.theta())}
            for n in self.tracks[t]:
                J = marg.jointMarginalCovariance(gtsam.KeyVector([xkey(t), pkey(t, n)]))
                J = J.fullMatrix()
                H = _transform_to_jacobian(X, self.values.atPoint2(pkey(t, n)))
                k = self.cfg.rel_seen_scale if n in self._seen[t] else self.cfg.rel_unseen_scale
                want[n] = (J[3:, 3:], k * H @ J @ H.T)
            dims = sorted(f.factor.dim() for f in self.factors if bkey() in f.factor.keys()
                          and isinstance(f.factor, gtsam.CustomFactor))
            seen[t] = (est, fresh, want, dims, self.cfg.rel_range_px, bt is not None)
        return est

    monkeypatch.setattr(WindowSmoother, "estimate", spy)
    # Gauss-Newton to convergence: the last linearisation point is then the final values
    cfg = SmootherConfig(pixel_sigma=1.0, window=4, gauge_sigma=1e-3, odometry_bias_sigma=0.01,
                         max_iters=20, step_tol=1e-6)
    run = hybrid.run_rollout(model, seq, cfg)
    assert not run.refine_failed.any()
    assert sorted(seen) == list(range(seq.T))
    # the odometry factors on the bias of the last window: full readings (3 rows), gyro (1)
    assert seen[seq.T - 1][3] == [1, 3, 3] and seen[5][3] == [1, 1, 3]
    for est, fresh, want, _, range_px, root in seen.values():
        assert range_px == 0.0 and len(want) > 1 and root  # est: from the root clique
        for e, tol in ((fresh, 1e-6), (est, 1e-5)):
            def close(a, b):
                np.testing.assert_allclose(a, b, rtol=tol, atol=tol * np.abs(b).max())

            close(e.cam_cov, want["cam"])
            for n in e.pos:
                close(e.pos_cov[n], want[n][0])
                close(e.rel_cov[n], want[n][1])


def test_unseen_scale_widens_only_the_priors_of_tracks_out_of_view():
    # two tracks seen at frame 0; at frame 1 track 0 has a box, track 1 only the network's
    # prediction: its relative-position and velocity priors are widened by unseen_scale
    from hybrid_vb.smoother import pkey, xkey

    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    pred = Prediction(ego=np.array([0.4, 0.0, 0.02]), ego_cov=np.diag([0.01, 0.004, 0.001]),
                      pos=np.array([[5.0, 0.5], [6.0, -1.0]]),
                      pos_cov=np.stack([np.diag([0.1, 0.05]), np.diag([0.2, 0.07])]),
                      vel=np.zeros((2, 2)), vel_cov=np.stack([np.eye(2) * 0.1, np.eye(2) * 0.3]),
                      active=np.array([True, True]))
    boxes0 = {0: np.array([300.0, 180.0, 330.0, 300.0]),
              1: np.array([380.0, 190.0, 405.0, 290.0])}

    def covs(scale):
        sm = WindowSmoother(SmootherConfig(unseen_scale=scale), K, 1.6)
        sm.add_frame(0, np.zeros(3), {0: np.array([5.0, 0.5]), 1: np.array([6.0, -1.0])},
                     boxes0, {0: 0.85, 1: 0.85}, None, cam_prior_cov=np.zeros((3, 3)))
        sm.add_frame(1, np.array([0.4, 0.0, 0.02]),
                     {0: np.array([5.4, 0.5]), 1: np.array([6.4, -1.0])},
                     {0: boxes0[0]}, {0: 0.85, 1: 0.85}, pred)
        out = {}
        for f in sm.factors:
            keys = set(f.factor.keys())
            for n in (0, 1):
                if keys == {xkey(0), pkey(1, n)}:
                    out[("rel", n)] = f.factor.noiseModel().covariance()
                if keys == {xkey(0), pkey(0, n), pkey(1, n)}:
                    out[("vel", n)] = f.factor.noiseModel().covariance()
        assert len(out) == 4
        return out

    one, four = covs(1.0), covs(4.0)
    for k in one:
        np.testing.assert_allclose(four[k], (4.0 if k[1] == 1 else 1.0) * one[k], rtol=1e-9)


def test_relative_positions_held_against_the_current_camera_are_blind_to_common_motion():
    # rel_anchor="current": the network's position of a track at frame 1 (camera 0's frame)
    # is held against camera 1 as T^-1 p with its covariance rotated. Where camera 1 sits
    # exactly at the network's ego-motion, it states what the t - 1 factor states (same
    # whitened error); moving camera 1 and every frame-1 track together (a common motion, no
    # box moves) leaves it unchanged, where the t - 1 factor's error changes
    from hybrid_vb.smoother import pkey, xkey

    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    ego = np.array([0.4, 0.1, 0.3])
    pred = Prediction(ego=ego, ego_cov=np.diag([0.01, 0.004, 0.001]),
                      pos=np.array([[5.0, 0.5], [6.0, -1.0]]),
                      pos_cov=np.stack([np.array([[0.1, 0.03], [0.03, 0.05]]),
                                        np.diag([0.2, 0.07])]),
                      vel=np.zeros((2, 2)), vel_cov=np.stack([np.eye(2) * 0.1] * 2),
                      active=np.array([True, True]))
    boxes0 = {0: np.array([300.0, 180.0, 330.0, 300.0]),
              1: np.array([380.0, 190.0, 405.0, 290.0])}

    def rel_factors(anchor):
        sm = WindowSmoother(SmootherConfig(rel_anchor=anchor), K, 1.6)
        sm.add_frame(0, np.zeros(3), {0: np.array([5.0, 0.5]), 1: np.array([6.0, -1.0])},
                     boxes0, {0: 0.85, 1: 0.85}, None, cam_prior_cov=np.zeros((3, 3)))
        sm.add_frame(1, ego, {0: np.array([5.3, 0.6]), 1: np.array([6.1, -0.8])},
                     {0: boxes0[0]}, {0: 0.85, 1: 0.85}, pred)
        cam = xkey(0) if anchor == "previous" else xkey(1)
        out = {n: f.factor for f in sm.factors for n in (0, 1)
               if set(f.factor.keys()) == {cam, pkey(1, n)}}
        assert len(out) == 2
        return out

    prev, cur = rel_factors("previous"), rel_factors("current")
    rng = np.random.default_rng(3)
    T1 = gtsam.Pose2(*ego)
    for _ in range(5):
        v = gtsam.Values()
        v.insert(xkey(0), gtsam.Pose2(0.0, 0.0, 0.0))
        v.insert(xkey(1), T1)
        for n in (0, 1):
            v.insert(pkey(1, n), pred.pos[n] + rng.normal(scale=0.5, size=2))
        for n in (0, 1):  # camera 1 at the ego-motion: the same statement
            assert cur[n].error(v) > 1e-4
            np.testing.assert_allclose(cur[n].error(v), prev[n].error(v), rtol=1e-9)
        moved = T1.compose(gtsam.Pose2(*rng.normal(scale=0.3, size=3)))
        w = gtsam.Values()
        w.insert(xkey(0), gtsam.Pose2(0.0, 0.0, 0.0))
        w.insert(xkey(1), moved)
        for n in (0, 1):
            w.insert(pkey(1, n), moved.transformFrom(T1.transformTo(v.atPoint2(pkey(1, n)))))
            np.testing.assert_allclose(cur[n].error(w), cur[n].error(v), rtol=1e-9)
            assert abs(prev[n].error(w) - prev[n].error(v)) > 1e-3
    with pytest.raises(ValueError, match="rel_anchor"):
        WindowSmoother(SmootherConfig(rel_anchor="next"), K, 1.6)
    # with full odometry readings the previous camera holds them (odometry_rel_anchor)
    assert SmootherConfig(rel_anchor="current").with_full_odometry().rel_anchor == "previous"
    assert SmootherConfig(odometry_rel_anchor="current").with_full_odometry().rel_anchor \
        == "current"


def test_odometry_accel_sigma_replaces_the_constant_velocity_prior_with_full_readings():
    cfg = SmootherConfig(accel_sigma=0.05, odometry_accel_sigma=0.2)
    assert cfg.with_full_odometry().accel_sigma == 0.2
    assert cfg.accel_sigma == 0.05  # the config itself is left alone
    assert SmootherConfig(accel_sigma=0.05).with_full_odometry().accel_sigma == 0.05
    # the window's constant-velocity factors carry it: a track's second difference a costs
    # 0.5 |a|^2 / sigma^2
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    for c, sigma in ((cfg, 0.05), (cfg.with_full_odometry(), 0.2)):
        sm = WindowSmoother(c, K, 1.6)
        pred = Prediction(ego=np.array([0.4, 0.0, 0.0]), ego_cov=np.eye(3) * 0.01,
                          pos=np.array([[3.0, 0.5]]), vel=np.array([[0.3, 0.0]]),
                          pos_cov=np.eye(2)[None] * 0.04, vel_cov=np.eye(2)[None] * 0.04,
                          active=np.array([True]))
        for t in range(3):
            sm.add_frame(t, [0.4 * t, 0.0, 0.0], {0: np.array([3.0 + 0.3 * t + 0.1 * t * t, 0.5])},
                         {}, {}, None if t == 0 else pred)
        cv = [f.factor for f in sm.factors if isinstance(f.factor, gtsam.LinearContainerFactor)]
        assert len(cv) == 1
        np.testing.assert_allclose(cv[0].error(sm.values), 0.5 * 0.2**2 / sigma**2, rtol=1e-9)
    for bad in (0.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="odometry_accel_sigma"):
            WindowSmoother(SmootherConfig(odometry_accel_sigma=bad), K, 1.6)
    with pytest.raises(ValueError, match="accel_sigma"):
        WindowSmoother(SmootherConfig(accel_sigma=0.0), K, 1.6)


# ------------------------------------------------------------------ the foot point
K_FOOT = np.array([[600.0, 0, 640], [0, 600.0, 360], [0, 0, 1]])


def _reprojection_error(reproject, box, half, image_height=720.0):
    """Whitened error of the one reprojection factor of ``box`` on a camera at the origin and
    the true point (3, 1), seen with half height ``half``."""
    cfg = SmootherConfig(reproject=reproject, huber_k=None, pixel_sigma=0.5)
    sm = WindowSmoother(cfg, K_FOOT, 1.6, image_height)
    sm.add_frame(0, np.zeros(3), {0: np.array([3.0, 1.0])}, {0: box}, {0: half}, None)
    (f,) = [x.factor for x in sm.factors]
    return f, np.asarray(f.whitenedError(sm.values))


def test_foot_reprojection_needs_no_height():
    """A 1.9 m pedestrian seen exactly: through the box's bottom centre the factor is exact at
    the truth whatever height is assumed; through its half-height point it is off by the
    height's error. Row noise: sqrt(2) pixel_sigma (one edge), column pixel_sigma."""
    box = geo.box_from_ground(np.array([3.0, 1.0]), 1.9, 0.5, 1.6, K_FOOT)
    f, e = _reprojection_error("foot", box, 0.85)
    np.testing.assert_allclose(e, 0.0, atol=1e-9)
    assert np.abs(_reprojection_error("centre", box, 0.85)[1]).max() > 10.0
    np.testing.assert_allclose(_reprojection_error("centre", box, 0.95)[1], 0.0, atol=1e-9)
    box2 = box + np.array([0.0, 0.0, 0.0, 1.0])  # the bottom edge 1 px low
    np.testing.assert_allclose(_reprojection_error("foot", box2, 0.85)[1],
                               [0.0, -1.0 / (np.sqrt(2.0) * 0.5)], atol=1e-9)  # h(x) - z


def test_a_box_cut_by_the_image_bottom_keeps_the_half_height_point():
    """A box ending on the image's bottom border may have lost its feet to it: the foot mode
    then uses its half-height point (the error depends on the height again); a box ending
    above or below the border keeps its foot."""
    box = geo.box_from_ground(np.array([3.0, 1.0]), 1.9, 0.5, 1.6, K_FOOT)
    rows = float(box[3]) + 0.5  # the bottom edge half a pixel above the last row
    e = _reprojection_error("foot", box, 0.85, image_height=rows)[1]
    assert np.abs(e).max() > 10.0
    np.testing.assert_allclose(_reprojection_error("foot", box, 0.95, rows)[1], 0.0,
                               atol=1e-9)
    for other in (rows + 2.0, rows - 2.0):  # cut boxes end on the border: these were not cut
        np.testing.assert_allclose(_reprojection_error("foot", box, 0.85, other)[1], 0.0,
                                   atol=1e-9)
    np.testing.assert_allclose(_reprojection_error("foot", box, 0.85, None)[1], 0.0,
                               atol=1e-9)


def test_track_heights_skip_boxes_that_end_on_the_image_bottom():
    from hybrid_vb.track_heights import TrackHeights

    seq = next(R.render_scene("students", "intra", "val", R.RenderConfig(condition="ideal"),
                              seed=1))
    h = TrackHeights(seq)
    rows = float(seq.image_size[1])
    h.observe(0, np.array([600.0, 200.0, 640.0, rows - 0.5]))  # on the border
    h.observe(0, np.array([600.0, 200.0, 640.0, rows + 0.8]))
    assert h.half(0) == 0.5 * seq.pedestrian_height  # still the assumed height
    box = geo.box_from_ground(np.array([6.0, 0.5]), 1.9, 0.5, seq.camera_height,
                              seq.intrinsics)
    h.observe(0, box)
    assert h.half(0) == pytest.approx(0.95)


def test_yaw_drift_adds_the_summed_yaw_std_squared_to_the_camera_yaw(model, seq):
    # yaw_drift_sigma: frame t's camera yaw variance grows by (sigma Y_t)^2, Y_t the network's
    # yaw std summed over steps 1..t, computed here from the predictions the run reports;
    # online, fixed-lag and batch; estimate, positions and the camera's position untouched
    from hybrid_vb.records import yaw_drift_variance

    s = short(seq)
    sig = 0.7
    for kind in ("smoothed", "batch"):
        preds = {}
        base = hybrid.run_rollout(model, s, SmootherConfig(pixel_sigma=1.0),
                                  smoothed_cov=kind == "smoothed", batch=kind == "batch")
        cfg = SmootherConfig(pixel_sigma=1.0, yaw_drift_sigma=sig)
        drift = hybrid.run_rollout(model, s, cfg, smoothed_cov=kind == "smoothed",
                                   batch=kind == "batch",
                                   on_prediction=lambda t, p: preds.__setitem__(t, p.ego_cov))
        Y = np.cumsum([0.0] + [np.sqrt(preds[t][2, 2]) for t in range(1, s.T)])
        assert Y[-1] > 0
        np.testing.assert_allclose(drift.yaw_std_sum, Y, rtol=1e-12)
        add = (sig * Y) ** 2
        assert yaw_drift_variance(cfg, Y[3]) == pytest.approx(add[3])
        for c in ("camera_cov", "smoothed_camera_cov"):
            got, want = getattr(drift, c), getattr(base, c)
            np.testing.assert_allclose(got[:, 2, 2], want[:, 2, 2] + add, rtol=1e-10)
            np.testing.assert_allclose(got[:, :2, :], want[:, :2, :], rtol=1e-10, atol=1e-15)
        for a in ("camera", "positions", "positions_cov", "smoothed_positions_cov"):
            np.testing.assert_array_equal(getattr(drift, a), getattr(base, a))
        np.testing.assert_allclose(drift.yaw_drift_var, add, rtol=1e-12)
        np.testing.assert_allclose(drift.smoothed_yaw_drift_var, add, rtol=1e-12)
        raw = {"camera": base.camera, "positions": base.positions,
               "camera_cov": base.camera_cov, "positions_cov": base.positions_cov}
        res = hybrid.to_result(s, drift, raw, "rollout", kind)
        np.testing.assert_allclose(res.extras["yaw_drift_variance"], add, rtol=1e-12)
        np.testing.assert_allclose(res.camera_cov[:, 2, 2] - res.extras["yaw_drift_variance"],
                                   base.smoothed_camera_cov[:, 2, 2], rtol=1e-9, atol=1e-15)


def test_a_yaw_reading_counts_its_own_yaw_drift_on_the_clock():
    from hybrid_vb.records import DriftClock, odometry_yaw_step, yaw_drift_variance

    cfg = SmootherConfig(yaw_drift_sigma=0.5, odometry_yaw_drift_sigma=0.002,
                         gyro_yaw_drift_sigma=0.006).with_odometry_ramps("scaled")
    # a reading that states the sigma the ramps were chosen at: the ramps as configured
    sigma = np.array([0.01, 0.01, cfg.odometry_ramp_ref[1]])
    wheel = (np.array([0.4, 0.0, 0.02]), sigma)
    gyro = (np.array([np.nan, np.nan, 0.02]), sigma)
    none = (np.full(3, np.nan), sigma)
    assert odometry_yaw_step(cfg, wheel) == pytest.approx(0.004)
    assert odometry_yaw_step(cfg, gyro) == pytest.approx(0.012)
    assert odometry_yaw_step(cfg, none) is None and odometry_yaw_step(cfg, None) is None
    assert odometry_yaw_step(SmootherConfig(odometry_yaw_drift_sigma=0.002), wheel) is None
    # a sensor that states 3x the yaw noise drifts 3x as fast; without a reference, as set
    loud = (wheel[0], sigma * [1.0, 1.0, 3.0])
    assert odometry_yaw_step(cfg, loud) == pytest.approx(3 * 0.004, rel=1e-12)
    assert odometry_yaw_step(replace(cfg, odometry_ramp_ref=None), loud) == pytest.approx(0.004)
    c = DriftClock()
    net = np.diag([0.01, 0.01, 0.04])  # yaw std 0.2 rad
    c.tick(0)
    c.tick(1, net)  # network: 0.2
    c.tick(2, net, yaw_step=odometry_yaw_step(cfg, wheel))  # wheel: 0.004
    c.tick(3, net, yaw_step=odometry_yaw_step(cfg, gyro))  # gyro: 0.012
    c.tick(4, None)  # no prediction: the network's last step again
    assert c.yaw(3) == pytest.approx(0.216) and c.yaw(4) == pytest.approx(0.416)
    # in rad: the std grows by 0.5 x 0.2 = 0.1, then by 0.002 and 0.006 as configured
    assert np.sqrt(yaw_drift_variance(cfg, c.yaw(3))) == pytest.approx(0.1 + 0.002 + 0.006)
    assert yaw_drift_variance(SmootherConfig(), 3.0) == 0.0
    with pytest.raises(ValueError, match="yaw"):
        yaw_drift_variance(cfg, None)
