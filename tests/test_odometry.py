"""Odometry in sequence.npz (FORMAT.md): validation, simulation, resampling."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb import geometry as geo
from hybrid_vb.data.cli import main as data_main
from hybrid_vb.data.odometry import OdometryConfig, parse_params, simulate, with_odometry
from hybrid_vb.errors import ConfigError, FormatError
from hybrid_vb.framerate import compose_odometry
from hybrid_vb.sequence import load_sequence, validate_sequence_arrays

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _arrays(odo=None, sigma=None):
    seq = load_sequence(EXAMPLES / "hotel_ideal.npz")
    a = seq.to_arrays()
    if odo is not None:
        a["odometry"] = odo
    if sigma is not None:
        a["odometry_sigma"] = sigma
    return a, seq.T


def test_valid_odometry_loads_with_gaps_and_gyro_rows():
    a, T = _arrays()
    odo = np.tile([0.4, 0.0, 0.01], (T - 1, 1))
    odo[2] = np.nan  # no reading
    odo[3, :2] = np.nan  # gyro only
    a["odometry"], a["odometry_sigma"] = odo, np.array([0.02, 0.02, 0.01])
    seq = validate_sequence_arrays(a)
    np.testing.assert_array_equal(seq.odometry, odo)
    back = validate_sequence_arrays(seq.to_arrays())
    np.testing.assert_array_equal(back.odometry_sigma, [0.02, 0.02, 0.01])


@pytest.mark.parametrize("case, words", [
    ("shape", "expected shape"), ("no_sigma", "needs 'odometry_sigma'"),
    ("sigma_zero", "> 0"), ("sigma_nan", "> 0"), ("partial_nan", "all NaN, all finite"),
    ("inf", "infinite"), ("sigma_alone", "without 'odometry'")])
def test_malformed_odometry_is_refused_in_one_line(case, words):
    a, T = _arrays()
    odo, sig = np.zeros((T - 1, 3)), np.array([0.02, 0.02, 0.01])
    if case == "shape":
        odo = np.zeros((T, 3))
    if case == "sigma_zero":
        sig = np.array([0.0, 0.02, 0.01])
    if case == "sigma_nan":
        sig = np.array([np.nan, 0.02, 0.01])
    if case == "partial_nan":
        odo[1, 2] = np.nan
    if case == "inf":
        odo[1, 0] = np.inf
    if case != "sigma_alone":
        a["odometry"] = odo
    if case != "no_sigma":
        a["odometry_sigma"] = sig
    with pytest.raises(FormatError) as e:
        validate_sequence_arrays(a, where="f.npz")
    msg = str(e.value)
    assert words in msg and "f.npz" in msg and "odometry" in msg and "\n" not in msg


def test_wheel_and_gyro_simulation_follow_their_noise_model():
    rng = np.random.default_rng(0)
    T = 4001
    steps = np.column_stack([np.full(T - 1, 0.5), np.zeros(T - 1), np.full(T - 1, 0.01)])
    cam = np.zeros((T, 3))
    for t in range(1, T):
        cam[t] = geo.pose_compose(cam[t - 1], steps[t - 1])
    cfg = OdometryConfig(kind="wheel")
    odo, drawn = simulate(cam, cfg, rng)
    assert odo.shape == (T - 1, 3)
    # per-sequence scale and yaw bias, per-step noise 3 % of the step + 0.5 cm, yaw 0.01
    assert np.mean(odo[:, 0]) / 0.5 == pytest.approx(drawn["scale"], abs=2e-3)
    assert np.std(odo[:, 0]) == pytest.approx(0.03 * 0.5 + 0.005, rel=0.08)
    assert np.mean(odo[:, 2] - 0.01) == pytest.approx(drawn["yaw_bias"], abs=1e-3)
    assert np.std(odo[:, 2]) == pytest.approx(0.01, rel=0.08)
    gyro, _ = simulate(cam, OdometryConfig(kind="gyro"), np.random.default_rng(0))
    assert np.isnan(gyro[:, :2]).all() and np.isfinite(gyro[:, 2]).all()


def test_with_odometry_is_seeded_and_stores_its_parameters():
    seq = load_sequence(EXAMPLES / "hotel_ideal.npz")
    a = with_odometry(seq, OdometryConfig(kind="wheel"), seed=3)
    b = with_odometry(seq, OdometryConfig(kind="wheel"), seed=3)
    c = with_odometry(seq, OdometryConfig(kind="wheel"), seed=4)
    np.testing.assert_array_equal(a.odometry, b.odometry)
    assert not np.allclose(a.odometry, c.odometry)
    assert float(a.extras["odometry_scale_std"]) == 0.02 and "odometry_drawn_scale" in a.extras
    validate_sequence_arrays(a.to_arrays())


def test_composed_readings_over_keyframe_spans():
    rng = np.random.default_rng(1)
    odo = np.column_stack([rng.uniform(0, 0.1, 20), rng.normal(0, 0.01, 20),
                           rng.normal(0, 0.05, 20)])
    cam = np.zeros((21, 3))
    for t in range(20):
        cam[t + 1] = geo.pose_compose(cam[t], odo[t])
    pick = np.arange(0, 21, 5)
    out = compose_odometry(odo, pick)
    np.testing.assert_allclose(out, geo.pose_between(cam[pick[:-1]], cam[pick[1:]]), atol=1e-12)
    odo[7, :2] = np.nan  # a gyro-only row: the span keeps its summed yaw only
    odo[12] = np.nan  # no reading: the span has none
    out = compose_odometry(odo, pick)
    assert np.isnan(out[1, :2]).all() and out[1, 2] == pytest.approx(odo[5:10, 2].sum())
    assert np.isnan(out[2]).all()


def _short_wheel_file(path):
    """The hotel example's first 8 frames with simulated wheel readings (seed 1), saved to
    ``path``; returns (the sequence without readings, with them)."""
    from hybrid_vb.sequence import save_sequence

    seq = load_sequence(EXAMPLES / "hotel_ideal.npz")
    T = 8
    seq = replace(seq, boxes=seq.boxes[:T], gt_camera=seq.gt_camera[:T],
                  gt_positions=seq.gt_positions[:T], frame_ids=seq.frame_ids[:T])
    odo = with_odometry(seq, OdometryConfig(kind="wheel"), seed=1)
    save_sequence(odo, path)
    return seq, odo


def test_smooth_uses_odometry_and_prints_the_baselines(tmp_path, capsys):

    from hybrid_vb.sequence import load_result
    from hybrid_vb.smooth import main as smooth_main

    seq, odo = _short_wheel_file(tmp_path / "odo.npz")
    assert smooth_main([str(tmp_path / "odo.npz"), "--out", str(tmp_path / "r.npz")]) == 0
    text = capsys.readouterr().out
    assert "odometry alone" in text and "refine-on, no odometry" in text
    res = load_result(tmp_path / "r.npz")
    np.testing.assert_allclose(res.extras["odometry_camera"][1],
                               geo.pose_compose(np.zeros(3), odo.odometry[0]), atol=1e-12)
    # the readings pull the camera: the hybrid with them differs from the one without
    assert not np.allclose(res.camera, res.extras["no_odometry_camera"])
    assert smooth_main([str(tmp_path / "odo.npz"), "--odometry", "off", "--out",
                        str(tmp_path / "r2.npz")]) == 0
    text = capsys.readouterr().out
    assert "odometry alone" not in text
    np.testing.assert_allclose(load_result(tmp_path / "r2.npz").camera,
                               res.extras["no_odometry_camera"], atol=1e-9)
    # the plot draws the dead reckoning beside the network and the refined camera
    from hybrid_vb.plots import draw_result

    fig = draw_result(odo, res)
    lines = {ln.get_label(): ln for ln in fig.axes[1].get_lines()}
    dr = lines["camera, odometry alone (dead reckoning)"]
    np.testing.assert_allclose(np.c_[dr.get_xdata(), dr.get_ydata()],
                               res.extras["odometry_camera"][:, :2])
    assert "camera, refined with odometry" in lines
    fig.canvas.draw()  # the legend: below the axes and their x label, inside the figure
    ax = fig.axes[1]
    leg = ax.get_legend().get_window_extent()
    assert leg.y1 < ax.xaxis.label.get_window_extent().y0 and leg.y0 > 0
    assert leg.y1 < ax.get_window_extent().y0
    fig2 = draw_result(seq, load_result(tmp_path / "r2.npz"))
    assert not any("odometry" in ln.get_label() for ln in fig2.axes[1].get_lines())
    # an imported file has no scene: the title names the file smooth gives
    from dataclasses import replace as with_

    fig3 = draw_result(with_(seq, scene=""), load_result(tmp_path / "r2.npz"), name="my_walk")
    title = fig3.axes[0].get_title()
    assert title.startswith("my_walk, batch estimate: tracks"), title


def test_one_step_reads_no_odometry_and_shows_no_odometry_rows(tmp_path, capsys):
    """The one-step protocol starts each frame from the true previous pose: no reading enters.
    Its table had a dead-reckoning row (a rollout estimate scored one-step) and a 'no
    odometry' row equal to refine-on; now neither, a line saying why, and a result that
    claims no odometry (no odometry_* keys, no 'with odometry' in the plot)."""
    from hybrid_vb.plots import draw_result
    from hybrid_vb.sequence import load_result
    from hybrid_vb.smooth import main as smooth_main

    seq, odo = _short_wheel_file(tmp_path / "odo.npz")
    assert smooth_main([str(tmp_path / "odo.npz"), "--protocol", "one-step", "--out",
                        str(tmp_path / "r.npz")]) == 0
    text = capsys.readouterr().out
    assert "| refine-on |" in text
    assert "| odometry alone |" not in text and "| refine-on, no odometry |" not in text
    assert ("one-step: the odometry readings of 1 file are not used (each frame starts from "
            "the true pose of the frame before): no odometry rows\n") in text
    res = load_result(tmp_path / "r.npz")
    assert not [k for k in res.extras if "odometry_" in k and k != "odometry_ramps"]
    fig = draw_result(odo, res)
    assert not any("odometry" in ln.get_label() for ln in fig.axes[1].get_lines())
    # the readings changed nothing: the same estimate as with --odometry off
    assert smooth_main([str(tmp_path / "odo.npz"), "--protocol", "one-step", "--odometry",
                        "off", "--out", str(tmp_path / "r2.npz")]) == 0
    off = load_result(tmp_path / "r2.npz")
    np.testing.assert_array_equal(res.camera, off.camera)
    np.testing.assert_array_equal(res.positions, off.positions)


def test_shipped_wheel_example_is_the_students_example_with_readings():
    plain = load_sequence(EXAMPLES / "students_noisy.npz")
    wheel = load_sequence(EXAMPLES / "students_wheel.npz")
    np.testing.assert_array_equal(wheel.boxes, plain.boxes)
    assert wheel.odometry.shape == (plain.T - 1, 3) and np.isfinite(wheel.odometry).all()
    again = with_odometry(plain, OdometryConfig(kind="wheel"), seed=0)
    np.testing.assert_array_equal(wheel.odometry, again.odometry)


def test_odometry_params_set_another_sensor_and_refuse_bad_pairs():
    cfg = parse_params("scale_std=0.04, yaw_bias_std=0.006", "wheel")
    assert cfg.scale_std == 0.04 and cfg.yaw_bias_std == 0.006 and cfg.noise_frac == 0.03
    assert parse_params(None, "gyro") == OdometryConfig(kind="gyro")
    # the stated sigma follows the parameters: hypot(noise at a 0.45 m step, scale error)
    s = parse_params("noise_frac=0.06,noise_floor=0.01,scale_std=0,yaw_noise=0.02,"
                     "yaw_bias_std=0", "wheel").stated_sigma()
    np.testing.assert_allclose(s, [0.06 * 0.45 + 0.01, 0.06 * 0.45 + 0.01, 0.02], rtol=1e-12)
    for text, words in (("scale=0.1", "NAME one of"), ("scale_std", "NAME=VALUE"),
                        ("yaw_noise=abc", "not a number"), ("yaw_noise=-1", ">= 0"),
                        ("noise_frac=nan", "finite"),
                        ("scale_std=0,noise_frac=0,noise_floor=0,yaw_noise=0,yaw_bias_std=0",
                         "stated sigma would be 0")):
        with pytest.raises(ConfigError) as e:
            parse_params(text, "wheel")
        assert words in str(e.value) and "--odometry-params" in str(e.value)
        assert "\n" not in str(e.value)


def test_data_build_writes_the_odometry_params_into_each_file(tmp_path, capsys):
    out = tmp_path / "w"
    args = ["build", "--scene", "hotel", "--condition", "ideal", "--split", "intra", "--part",
            "val", "--out", str(out), "--quiet", "--observer", "288", "--observer", "292",
            "--odometry", "wheel", "--odometry-seed", "5"]
    assert data_main([*args, "--odometry-params", "yaw_bias_std=0.006,noise_frac=0.05"]) == 0
    files = sorted(out.glob("*.npz"))
    assert files
    seq = load_sequence(files[0])
    assert float(seq.extras["odometry_yaw_bias_std"]) == 0.006
    assert float(seq.extras["odometry_noise_frac"]) == 0.05
    ref = parse_params("yaw_bias_std=0.006,noise_frac=0.05", "wheel")
    np.testing.assert_array_equal(seq.odometry_sigma, ref.stated_sigma())
    np.testing.assert_array_equal(
        seq.odometry, with_odometry(replace(seq, odometry=None, odometry_sigma=None), ref,
                                    5).odometry)
    capsys.readouterr()
    assert data_main([*args, "--odometry-params", "yaw_bias=1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--odometry-params" in err and "\n" not in err
    no_odo = [a for a in args if a not in ("--odometry", "wheel")]
    assert data_main([*no_odo, "--odometry-params", "yaw_bias_std=0.006"]) == 2
    assert "needs --odometry" in capsys.readouterr().err
