"""``smooth --odometry-ramps scaled``: the odometry's drift ramps follow the sensor's stated
sigma (SmootherConfig.odometry_ramp_ratio); "fixed", the default, keeps them as set."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb import hybrid
from hybrid_vb.data.odometry import OdometryConfig, parse_params
from hybrid_vb.errors import ConfigError
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.sequence import load_result, load_sequence, save_sequence
from hybrid_vb.smooth import DEFAULT_CHECKPOINT
from hybrid_vb.smoother import SmootherConfig
from hybrid_vb.smoother_config import ODOMETRY_RAMP_REF

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_the_reference_is_the_default_wheel_and_the_ratio_is_sigma_over_it():
    cfg = SmootherConfig().with_odometry_ramps("scaled")
    ref = OdometryConfig(kind="wheel").stated_sigma()
    # exactly: a file of the default simulated wheel keeps the ramps it was chosen with
    assert cfg.odometry_ramp_ref == ODOMETRY_RAMP_REF == (ref[0], ref[2])
    assert cfg.odometry_ramp_ratio(ref) == (1.0, 1.0)
    loud = parse_params("scale_std=0.04,noise_frac=0.06,noise_floor=0.01,yaw_noise=0.02,"
                        "yaw_bias_std=0.006", "wheel").stated_sigma()
    np.testing.assert_allclose(cfg.odometry_ramp_ratio(loud), [2.0, 2.0], rtol=1e-12)
    # the position's: the rms of the translation's and the yaw's ratios
    r_xy, r_yaw = 0.1 / ref[0], 0.05 / ref[2]
    assert cfg.odometry_ramp_ratio(np.array([0.1, 0.1, 0.05])) == pytest.approx(
        (np.sqrt((r_xy ** 2 + r_yaw ** 2) / 2), r_yaw), rel=1e-12)
    assert replace(cfg, odometry_ramp_ref=None).odometry_ramp_ratio(loud) == (1.0, 1.0)
    assert SmootherConfig().odometry_ramp_ratio(loud) == (1.0, 1.0)  # the default: fixed
    assert cfg.with_odometry_ramps("fixed").odometry_ramp_ref is None
    # "yaw": only the yaw's ramp follows the sigma
    assert cfg.with_odometry_ramps("yaw").odometry_ramp_ratio(
        np.array([0.1, 0.1, 0.05])) == pytest.approx((1.0, r_yaw), rel=1e-12)
    with pytest.raises(ConfigError, match="--odometry-ramps must be one of fixed, yaw, scaled"):
        cfg.with_odometry_ramps("auto")
    assert cfg.odometry_ramp_ratio(None) == (1.0, 1.0)
    assert cfg.odometry_ramp_ratio(np.array([np.nan, 1.0, 0.0])) == (1.0, 1.0)


@pytest.mark.parametrize("batch", [False, True])
def test_a_file_that_states_twice_the_noise_gets_twice_the_ramps(batch):
    model, _, calib, _ = load_checkpoint(DEFAULT_CHECKPOINT)
    cfg = SmootherConfig.from_dict(calib["smoother"]).with_odometry_ramps("scaled")
    seq = load_sequence(EXAMPLES / "students_wheel.npz")
    T = 8
    seq = replace(seq, boxes=seq.boxes[:T], gt_camera=seq.gt_camera[:T],
                  gt_positions=seq.gt_positions[:T], frame_ids=seq.frame_ids[:T],
                  odometry=seq.odometry[:T - 1])
    assert cfg.odometry_ramp_ratio(seq.odometry_sigma) == (1.0, 1.0)
    runs = {k: hybrid.run_rollout(model, replace(seq, odometry_sigma=k * seq.odometry_sigma),
                                  cfg, batch=batch, smoothed_cov=not batch) for k in (1.0, 2.0)}
    t = np.arange(T)
    full = cfg.with_full_odometry()
    # the position ramp: (t sigma_d r)^2 with sigma_d = odometry_drift_sigma, r = 1, 2
    for k, run in runs.items():
        want = (t * cfg.odometry_drift_sigma * k) ** 2
        np.testing.assert_allclose(run.drift_var, want, rtol=1e-12)
        np.testing.assert_allclose(run.smoothed_drift_var, want, rtol=1e-12)
        # the yaw's: every step a full reading, so its std grows by odometry_yaw_drift_sigma r
        want = (t * full.odometry_yaw_drift_sigma * k) ** 2
        np.testing.assert_allclose(run.yaw_drift_var, want, rtol=1e-9)
        np.testing.assert_allclose(run.smoothed_yaw_drift_var, want, rtol=1e-9)
    # the ramps are inside the reported covariances: the camera's minus them is positive
    for run in runs.values():
        graph = run.smoothed_camera_cov[:, 0, 0] - run.smoothed_drift_var
        assert (graph[1:] > 0).all()


def test_smooth_odometry_ramps_scaled_widens_only_the_covariances(tmp_path, capsys):
    from hybrid_vb.smooth import main as smooth_main

    seq = load_sequence(EXAMPLES / "students_wheel.npz")
    T = 8
    seq = replace(seq, boxes=seq.boxes[:T], gt_camera=seq.gt_camera[:T],
                  gt_positions=seq.gt_positions[:T], frame_ids=seq.frame_ids[:T],
                  odometry=seq.odometry[:T - 1], odometry_sigma=3.0 * seq.odometry_sigma)
    save_sequence(seq, tmp_path / "loud.npz")
    res = {}
    for choice in ("fixed", "yaw", "scaled"):
        out = tmp_path / f"{choice}.npz"
        args = [str(tmp_path / "loud.npz"), "--out", str(out), "--quiet"]
        assert smooth_main(args + ([] if choice == "fixed" else
                                   ["--odometry-ramps", choice])) == 0
        res[choice] = load_result(out)
        assert str(res[choice].extras["odometry_ramps"]) == choice
    fixed, yaw, scaled = res["fixed"], res["yaw"], res["scaled"]
    # "yaw": the yaw's ramp 3x as steep, the position's as fixed
    np.testing.assert_array_equal(yaw.extras["drift_variance"], fixed.extras["drift_variance"])
    np.testing.assert_array_equal(yaw.positions_cov, fixed.positions_cov)
    np.testing.assert_allclose(yaw.extras["yaw_drift_variance"],
                               9.0 * fixed.extras["yaw_drift_variance"], rtol=1e-9)
    # the same estimate; a ramp 3x as steep (the file states 3x the default wheel's sigma)
    np.testing.assert_array_equal(scaled.camera, fixed.camera)
    np.testing.assert_array_equal(scaled.positions, fixed.positions)
    np.testing.assert_allclose(scaled.extras["drift_variance"],
                               9.0 * fixed.extras["drift_variance"], rtol=1e-12)
    np.testing.assert_allclose(scaled.extras["yaw_drift_variance"],
                               9.0 * fixed.extras["yaw_drift_variance"], rtol=1e-9)
    assert (scaled.extras["drift_variance"][1:] > 0).all()
    # --skip-existing redoes a result written with the other choice, keeps its own
    capsys.readouterr()
    out = tmp_path / "fixed.npz"
    assert smooth_main([str(tmp_path / "loud.npz"), "--out", str(out), "--skip-existing",
                        "--odometry-ramps", "scaled", "--quiet"]) == 0
    np.testing.assert_allclose(load_result(out).extras["drift_variance"],
                               scaled.extras["drift_variance"], rtol=1e-12)
