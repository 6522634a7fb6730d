"""hybrid_vb.robust_cv: Huber's kernel on the constant-velocity factors by reweighting, against
gtsam's own robust noise model (``noiseModel.Robust`` with ``mEstimator.Huber``)."""

import gtsam
import numpy as np
import pytest
from batch_runs import EXAMPLES, example_batch
from gtsam.symbol_shorthand import L

from factors.motion import constant_velocity_factor_error
from hybrid_vb.robust_cv import huber_sigma, reweight_cv
from hybrid_vb.smoother_base import _Factor

SIGMA, K = 0.05, 1.5


def test_huber_sigma_closed_form():
    assert huber_sigma(0.0, SIGMA, K) == SIGMA
    assert huber_sigma(K * SIGMA, SIGMA, K) == SIGMA
    r = 0.4
    w = K * SIGMA / r  # Huber's weight beyond the threshold
    assert huber_sigma(r, SIGMA, K) == pytest.approx(SIGMA / np.sqrt(w), rel=1e-12)
    with pytest.raises(ValueError, match="batch_accel_huber"):
        huber_sigma(0.1, 0.0, K)


class _Graph:
    """The part of a smoother :func:`reweight_cv` reads: its factor records."""

    def __init__(self, factors):
        self.factors = factors


def _walk(rng, T=12):
    """A walk that turns at frame 6, measured with 3 cm noise per axis."""
    v0, v1 = np.array([0.5, 0.0]), np.array([0.2, 0.4])
    p = [np.zeros(2)]
    for t in range(1, T):
        p.append(p[-1] + (v0 if t < 6 else v1))
    return np.array(p) + rng.normal(0, 0.03, (T, 2))


def test_reweighting_converges_to_gtsams_huber_estimate():
    from factors import make_constant_velocity_factor

    rng = np.random.default_rng(2020)
    z = _walk(rng)
    T = len(z)
    meas = gtsam.noiseModel.Isotropic.Sigma(2, 0.03)
    priors = [gtsam.PriorFactorPoint2(L(t), z[t], meas) for t in range(T)]
    keys = [(L(t - 2), L(t - 1), L(t)) for t in range(2, T)]
    init = gtsam.Values()
    for t in range(T):
        init.insert(L(t), z[t])

    # gtsam's own: the CV factor with a robust Huber noise model, Levenberg-Marquardt
    robust = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(K),
                                            gtsam.noiseModel.Isotropic.Sigma(2, SIGMA))
    g = gtsam.NonlinearFactorGraph()
    for f in priors:
        g.add(f)
    for k in keys:
        g.add(gtsam.CustomFactor(robust, list(k), constant_velocity_factor_error))
    prm = gtsam.LevenbergMarquardtParams()
    prm.setRelativeErrorTol(1e-14)
    prm.setAbsoluteErrorTol(1e-14)
    prm.setMaxIterations(500)
    ref = gtsam.LevenbergMarquardtOptimizer(g, init, prm).optimize()

    # ours: linear CV factors, reweighted at each solution and solved again
    sm = _Graph([_Factor(make_constant_velocity_factor(*k, SIGMA), (0, 1, 2), False, k)
                 for k in keys])
    v = init
    for _ in range(200):
        wide = reweight_cv(sm, v, SIGMA, K)
        g2 = gtsam.NonlinearFactorGraph()
        for f in priors:
            g2.add(f)
        for f in sm.factors:
            g2.add(f.factor)
        v = gtsam.GaussNewtonOptimizer(g2, v).optimize()
    assert wide >= 1  # the turn is beyond the threshold: the check is not the Gaussian one
    got = np.array([v.atPoint2(L(t)) for t in range(T)])
    want = np.array([ref.atPoint2(L(t)) for t in range(T)])
    gauss = gtsam.NonlinearFactorGraph()  # the Gaussian estimate differs: the test can fail
    for f in priors:
        gauss.add(f)
    for k in keys:
        gauss.add(make_constant_velocity_factor(*k, SIGMA))
    vg = gtsam.GaussNewtonOptimizer(gauss, init).optimize()
    plain = np.array([vg.atPoint2(L(t)) for t in range(T)])
    assert np.abs(plain - want).max() > 1e-3
    np.testing.assert_allclose(got, want, atol=1e-7)


def test_a_real_batch_is_reweighted_at_its_own_solution():
    """After the pass, every constant-velocity factor's std is Huber's at the first solve's
    values (recomputed here from those values), some are widened, and the solution moves."""
    from dataclasses import replace

    from hybrid_vb.estimator import DEFAULT_CHECKPOINT
    from hybrid_vb.model.checkpoint import load_checkpoint
    from hybrid_vb.smoother import SmootherConfig

    cfg = SmootherConfig.from_dict(load_checkpoint(DEFAULT_CHECKPOINT)[2]["smoother"])
    plain = example_batch(replace(cfg, batch_accel_huber=None))
    hub = example_batch(replace(cfg, batch_accel_huber=(SIGMA, K, 1)))
    cvs = [f for f in hub.sm.factors if f.cv is not None]
    assert len(cvs) > 20 and hub.huber_wide > 0
    v0 = plain.sm.values  # the first solve of the Huber run is this one
    for f in cvs:
        p0, p1, p2 = (np.asarray(v0.atPoint2(k)) for k in f.cv)
        r = np.linalg.norm(p2 - 2 * p1 + p0)
        want = SIGMA if r <= K * SIGMA else np.sqrt(SIGMA * r / K)
        e = np.array([0.3, -0.2])  # a test residual: the factor's error is (e / std)^2 / 2
        v = gtsam.Values()
        for k, p in zip(f.cv, (np.zeros(2), np.zeros(2), e)):
            v.insert(k, p)
        assert f.factor.error(v) == pytest.approx(0.5 * (e @ e) / want ** 2, rel=1e-9)
    moved = max(np.linalg.norm(hub.sm.values.atPoint2(k) - v0.atPoint2(k))
                for f in cvs for k in f.cv)
    assert moved > 1e-3


def test_full_odometry_takes_its_own_huber_pass():
    from dataclasses import replace

    from hybrid_vb.smoother import SmootherConfig

    cfg = SmootherConfig()
    assert cfg.batch_accel_huber is None  # without odometry: off
    assert cfg.with_full_odometry().batch_accel_huber == (0.05, 1.5, 2)  # docs/RESULTS.md
    off = replace(cfg, odometry_batch_accel_huber=None)
    assert off.with_full_odometry().batch_accel_huber is None
    on = replace(cfg, odometry_batch_accel_huber=[0.1, 1.0, 1])  # as a checkpoint stores it
    assert on.with_full_odometry().batch_accel_huber == (0.1, 1.0, 1)


def test_robust_motion_choices_on_the_shipped_calibration():
    from hybrid_vb.errors import ConfigError
    from hybrid_vb.estimator import DEFAULT_CHECKPOINT, _calibrated_config
    from hybrid_vb.robust_cv import ROBUST_MOTION, robust_motion_config

    cfg = _calibrated_config(DEFAULT_CHECKPOINT, "rollout")
    assert cfg.batch_accel_huber is None  # without odometry the shipped batch has no pass
    assert robust_motion_config(cfg, "default") == cfg
    on = robust_motion_config(cfg, "on")
    assert on.batch_accel_huber == ROBUST_MOTION
    # a wheel keeps the pass it was chosen with
    assert on.with_full_odometry().batch_accel_huber == cfg.with_full_odometry().batch_accel_huber
    off = robust_motion_config(cfg, "off")
    assert off.batch_accel_huber is None and off.with_full_odometry().batch_accel_huber is None
    with pytest.raises(ConfigError, match="--robust-motion must be one of"):
        robust_motion_config(cfg, "maybe")


def test_robust_motion_option_reaches_the_batch(tmp_path, capsys):
    """``smooth --robust-motion on`` moves the batch's pedestrians (the pass runs), records the
    choice, and is refused without the batch."""
    from hybrid_vb.sequence import load_result
    from hybrid_vb.smooth import main as smooth_main

    src = EXAMPLES / "hotel_ideal.npz"
    runs = {}
    for choice in ("default", "on"):
        out = tmp_path / f"{choice}.result.npz"
        assert smooth_main([str(src), "--robust-motion", choice, "--out", str(out),
                            "--quiet"]) == 0
        runs[choice] = load_result(out)
        assert str(runs[choice].extras["robust_motion"]) == choice
    np.testing.assert_array_equal(runs["on"].extras["online_camera"],
                                  runs["default"].extras["online_camera"])
    assert np.nanmax(np.abs(runs["on"].positions - runs["default"].positions)) > 1e-4
    # --skip-existing reuses a result only if it was written with the same choice
    out = tmp_path / "default.result.npz"
    assert smooth_main([str(src), "--robust-motion", "on", "--out", str(out), "--quiet",
                        "--skip-existing"]) == 0
    np.testing.assert_array_equal(load_result(out).positions, runs["on"].positions)
    assert smooth_main([str(src), "--estimate", "online", "--robust-motion", "on", "--out",
                        str(tmp_path / "x.npz")]) == 2
    assert "--robust-motion on needs --estimate batch" in capsys.readouterr().err


def test_residual_scale_is_the_per_axis_std_of_gaussian_second_differences():
    """cv_residual_scale on points whose second differences are Gaussian with per-axis std s
    (a closed form: the median of a 2-d norm is s sqrt(2 ln 2)) recovers s, and a few large
    turns barely move it."""
    from factors import make_constant_velocity_factor
    from hybrid_vb.robust_cv import cv_residual_scale

    rng = np.random.default_rng(2121)
    s, T = 0.02, 4001
    acc = s * rng.standard_normal((T - 2, 2))
    acc[::50] += 1.0  # turns: 2 % of the steps far out
    vel = np.vstack([[1.0, 0.0], [1.0, 0.0] + np.cumsum(acc, axis=0)])
    pts = np.vstack([[0.0, 0.0], np.cumsum(vel, axis=0)])
    v = gtsam.Values()
    for t in range(T):
        v.insert(L(t), pts[t])
    keys = [(L(t - 2), L(t - 1), L(t)) for t in range(2, T)]
    sm = _Graph([_Factor(make_constant_velocity_factor(*k, 0.05), (0, 1, 2), False, k)
                 for k in keys])
    got = cv_residual_scale(sm, v)
    assert got == pytest.approx(s, rel=0.06)
    assert np.sqrt(np.mean(np.sum(acc ** 2, 1)) / 2) > 5 * s  # the rms would not be
    assert np.isnan(cv_residual_scale(_Graph([]), v))


def test_the_pass_takes_its_base_std_from_the_residuals_within_floor_and_sigma():
    from dataclasses import replace

    from hybrid_vb.estimator import DEFAULT_CHECKPOINT, _calibrated_config

    cfg = replace(_calibrated_config(DEFAULT_CHECKPOINT, "rollout"),
                  batch_accel_huber=(0.05, 1.5, 1))
    fixed = example_batch(cfg)
    assert fixed.huber_sigma == 0.05
    adapt = example_batch(replace(cfg, batch_accel_huber_floor=0.001))
    assert 0.001 < adapt.huber_sigma < 0.05  # from the residuals, inside the bounds
    floored = example_batch(replace(cfg, batch_accel_huber_floor=0.04))
    assert 0.04 <= floored.huber_sigma <= 0.05
