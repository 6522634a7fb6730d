"""`python -m hybrid_vb.data add-odometry`: a TUM pose log into a sequence's odometry keys
(hybrid_vb/data/odometry_import.py), checked against gtsam.Pose2 and a closed form."""

from __future__ import annotations

import math
from pathlib import Path

import gtsam
import numpy as np
import pytest

from hybrid_vb import geometry as geo
from hybrid_vb.data.cli import main as data_main
from hybrid_vb.data.odometry_import import poses_at, read_tum, readings_at, with_log
from hybrid_vb.errors import ConfigError, FormatError
from hybrid_vb.export import camera_tum
from hybrid_vb.sequence import Result, load_sequence

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "students_noisy.npz"


def _quat(yaw: float, roll: float = 0.0) -> tuple[float, float, float, float]:
    """(qx, qy, qz, qw) of Rz(yaw) Rx(roll)."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    return (cy * sr, sy * sr, sy * cr, cy * cr)


def _write_tum(path: Path, t, poses, roll=0.0, scale=1.0, z=0.0) -> Path:
    lines = ["# timestamp x y z qx qy qz qw"]
    for ti, (x, y, yaw) in zip(t, poses):
        q = [scale * v for v in _quat(yaw, roll)]
        lines.append(" ".join(repr(float(v)) for v in (ti, x, y, z, *q)))
    path.write_text("\n".join(lines) + "\n")
    return path


def _twist_log(tmp_path: Path, rate: float = 10.0, t0: float = 1000.0, span: float = 8.0,
               **kw):
    """A constant-twist walk P(t) = P0 Exp((t - t0) xi), sampled at ``rate`` Hz from t0."""
    xi = np.array([1.1, 0.15, 0.35])  # m/s forward, m/s left, rad/s
    p0 = np.array([2.0, -1.0, 0.7])
    t = t0 + np.arange(int(span * rate) + 1) / rate
    poses = np.array([geo.pose_compose(p0, geo.pose_exp((ti - t0) * xi)) for ti in t])
    return _write_tum(tmp_path / "odo.tum", t, poses, **kw), xi, p0


def test_constant_twist_readings_are_exact_and_match_gtsam(tmp_path):
    rng = np.random.default_rng(3)
    path, xi, p0 = _twist_log(tmp_path, z=0.4)  # any z
    log = read_tum(path)
    # frame times between samples (0.4 s apart, from an offset no sample sits on)
    times = 1000.0 + 0.137 + 0.4 * np.arange(15)
    odo = readings_at(log, times)
    step = geo.pose_exp(0.4 * xi)  # the SE(2) geodesic interpolation is exact on a twist
    np.testing.assert_allclose(odo, np.tile(step, (14, 1)), atol=1e-9)
    g = gtsam.Pose2.Expmap(0.4 * xi)
    np.testing.assert_allclose(step, [g.x(), g.y(), g.theta()], atol=1e-12)
    # each reading is gtsam's between of the two poses at the frame times
    P = poses_at(log, times, max_gap=1.0)
    for k in rng.choice(14, 5, replace=False):
        a, b = gtsam.Pose2(*P[k]), gtsam.Pose2(*P[k + 1])
        d = a.between(b)
        np.testing.assert_allclose(odo[k], [d.x(), d.y(), d.theta()], atol=1e-12)
    # ... and the poses lie on the walk
    truth = np.array([geo.pose_compose(p0, geo.pose_exp((ti - 1000.0) * xi)) for ti in times])
    np.testing.assert_allclose(P, truth, atol=1e-9)


def test_a_mounted_camera_reads_its_own_motion(tmp_path):
    """A camera at ``mount`` in the body frame moves by mount^-1 * step * mount (gtsam)."""
    path, xi, _ = _twist_log(tmp_path)
    mount = np.array([0.3, -0.1, 0.2])
    odo = readings_at(read_tum(path), 1000.0 + 0.4 * np.arange(6), mount=mount)
    m = gtsam.Pose2(*mount)
    want = m.inverse().compose(gtsam.Pose2.Expmap(0.4 * xi)).compose(m)
    np.testing.assert_allclose(odo, np.tile([want.x(), want.y(), want.theta()], (5, 1)),
                               atol=1e-9)
    assert abs(np.hypot(*odo[0, :2]) - np.hypot(*geo.pose_exp(0.4 * xi)[:2])) > 1e-3


def test_a_small_tilt_keeps_the_heading_and_a_large_one_is_refused(tmp_path):
    path, xi, _ = _twist_log(tmp_path, roll=math.radians(8.0))
    log = read_tum(path)
    assert abs(log.tilt_deg - 8.0) < 1e-6
    odo = readings_at(log, 1000.0 + 0.4 * np.arange(5))
    np.testing.assert_allclose(odo, np.tile(geo.pose_exp(0.4 * xi), (4, 1)), atol=1e-9)
    path, _, _ = _twist_log(tmp_path, roll=math.radians(90.0))  # a camera's optical frame
    with pytest.raises(FormatError, match=r"tilted 90 deg from level"):
        read_tum(path)
    # a yaw-only log written w first (qw qx qy qz) reads as a large tilt: refused, not misread
    t = 0.1 * np.arange(20)
    rows = [f"{ti} {ti} 0 0 {math.cos(0.1 * ti)} 0 0 {math.sin(0.1 * ti)}" for ti in t]
    (tmp_path / "wfirst.tum").write_text("\n".join(rows) + "\n")
    with pytest.raises(FormatError, match=r"qx qy qz qw \(not w first\)"):
        read_tum(tmp_path / "wfirst.tum")


def test_steps_outside_the_log_or_across_a_gap_have_no_reading(tmp_path):
    t = np.r_[np.arange(0.0, 2.01, 0.1), np.arange(4.0, 6.01, 0.1)]  # a 2 s gap
    poses = np.stack([t, 0.1 * t, 0.05 * t], axis=1)
    log = read_tum(_write_tum(tmp_path / "gap.tum", t, poses))
    times = -0.7 + 0.4 * np.arange(20)  # starts before the log, ends after it, no edge hit
    odo = readings_at(log, times, max_gap=1.0)
    inside = np.array([(0 < a < 2 and 0 < b < 2) or (4 < a < 6 and 4 < b < 6)
                       for a, b in zip(times[:-1], times[1:])])
    assert 0 < inside.sum() < inside.size - 4
    assert np.isfinite(odo).all(1).tolist() == inside.tolist()
    assert np.isnan(odo[~inside]).all()
    # a wider max_gap interpolates across the gap
    assert np.isfinite(readings_at(log, times, max_gap=3.0)).all(1).sum() > inside.sum()
    gyro = readings_at(log, times, kind="gyro")
    assert np.isnan(gyro[:, :2]).all()
    np.testing.assert_allclose(gyro[inside, 2], odo[inside, 2])


@pytest.mark.parametrize("text, match", [
    ("1 2 3 4 0 0 0\n", r"odo.tum:1: expected 8 numbers"),
    ("# c\n0 0 0 0 0 0 0 1\n1 x 0 0 0 0 0 1\n", r"odo.tum:3: not a number"),
    ("0 0 0 0 0 0 0 1\n1 nan 0 0 0 0 0 1\n", r"odo.tum:2: non-finite"),
    ("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 0\n", r"odo.tum:2: zero quaternion"),
    ("0 0 0 0 0 0 0 1\n0 1 0 0 0 0 0 1\n", r"odo.tum:2: timestamp 0.0 is not after"),
    ("0 0 0 0 0 0 0 1\n# c\n1 0 0 0 0 0 0.0998 5\n",
     r"odo.tum:3: the quaternion qx qy qz qw has norm 5.001, not 1 \(to 0.001\)"),
    ("0 0 0 0 0 0 0 1.0011\n1 0 0 0 0 0 0 1\n", r"odo.tum:1: .* has norm 1.0011, not 1"),
    ("0 0 0 0 0 0 0 1\n", r"needs at least 2 poses"),
    ("1700000000000000000 0 0 0 0 0 0 1\n1700000000100000000 0 0 0 0 0 0 1\n",
     r"divide nanoseconds by 1e9"),
])
def test_malformed_logs_are_one_line_errors(tmp_path, text, match):
    p = tmp_path / "odo.tum"
    p.write_text(text)
    with pytest.raises(FormatError, match=match) as e:
        read_tum(p)
    assert "\n" not in str(e.value)


def test_sequence_with_the_true_camera_log_reads_the_true_motion(tmp_path, capsys):
    """The example's true camera, written by export's own TUM writer at the frames' times,
    added back: every reading is the true step (pose_between of consecutive true poses)."""
    seq = load_sequence(EXAMPLE)
    gt = seq.gt_camera
    res = Result(track_ids=seq.track_ids, camera=gt, positions=np.zeros((seq.T, seq.N, 2)),
                 camera_cov=np.zeros((seq.T, 3, 3)), positions_cov=np.zeros((seq.T, seq.N, 2, 2)),
                 raw_camera=gt, raw_positions=np.zeros((seq.T, seq.N, 2)), protocol="rollout")
    text, n = camera_tum(res, 50.0 + seq.dt * np.arange(seq.T), camera_height=1.6)
    assert n == seq.T
    (tmp_path / "cam.tum").write_text(text)
    out = tmp_path / "with_odo.npz"
    rc = data_main(["add-odometry", str(EXAMPLE), "--tum", str(tmp_path / "cam.tum"),
                    "--sigma", "0.02", "0.02", "0.01", "--out", str(out)])
    assert rc == 0
    assert f"{seq.T - 1} of {seq.T - 1} frame steps with a wheel reading" in capsys.readouterr().out
    new = load_sequence(out)
    np.testing.assert_allclose(new.odometry, geo.pose_between(gt[:-1], gt[1:]), atol=1e-9)
    np.testing.assert_array_equal(new.odometry_sigma, [0.02, 0.02, 0.01])
    np.testing.assert_array_equal(new.boxes, seq.boxes)
    # the log started before the video: the frames sit 1.2 s into it
    rc = data_main(["add-odometry", str(EXAMPLE), "--tum", str(tmp_path / "cam.tum"),
                    "--sigma", "0.02", "0.02", "0.01", "--kind", "gyro",
                    "--first-frame-time", "51.2", "--out", str(out)])
    assert rc == 0
    new = load_sequence(out)
    k = 3  # 1.2 s / 0.4 s
    np.testing.assert_allclose(new.odometry[: seq.T - 1 - k, 2],
                               geo.pose_between(gt[k:-1], gt[k + 1:])[:, 2], atol=1e-9)
    assert np.isnan(new.odometry[:, :2]).all() and np.isnan(new.odometry[seq.T - 1 - k:]).all()


def test_bad_arguments_are_one_line_errors_and_write_nothing(tmp_path, capsys):
    seq = load_sequence(EXAMPLE)
    t = 10.0 + 0.1 * np.arange(50)
    log = read_tum(_write_tum(tmp_path / "odo.tum", t, np.stack([t, 0 * t, 0 * t], 1)))
    with pytest.raises(ConfigError, match=r"--sigma must be 3 finite numbers > 0"):
        with_log(seq, log, [0.02, 0.0, 0.01])
    with pytest.raises(ConfigError, match=r"--mount must be 3 finite numbers"):
        with_log(seq, log, [0.02, 0.02, 0.01], mount=[0.1, np.nan, 0.0])
    with pytest.raises(ConfigError, match=r"--max-gap must be a positive"):
        with_log(seq, log, [0.02, 0.02, 0.01], max_gap=0.0)
    with pytest.raises(ConfigError, match=r"no frame step lies inside the log's time span"):
        with_log(seq, log, [0.02, 0.02, 0.01], first_frame_time=100.0)
    out = tmp_path / "out.npz"
    rc = data_main(["add-odometry", str(EXAMPLE), "--tum", str(tmp_path / "odo.tum"), "--sigma",
                    "0.02", "0.02", "0.01", "--first-frame-time", "100", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and not out.exists()
    assert err.count("\n") == 0 and "--first-frame-time" in err


def test_a_quaternion_off_unit_is_refused_by_line_and_rounding_is_not(tmp_path, capsys):
    """The audit's log: qw = 5 in one row read a fifth of the turn there, exit 0. Now the CLI
    names the line; quaternions rounded to 3 decimals (norm within 1e-3) still read."""
    t = 10.0 + 0.1 * np.arange(50)
    poses = _walk(t)
    path = _write_tum(tmp_path / "odo.tum", t, poses)
    lines = path.read_text().splitlines()
    f = lines[7].split()  # the 7th pose, line 8 of the file (after the '#' header)
    f[-1] = "5"
    lines[7] = " ".join(f)
    path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out.npz"
    rc = data_main(["add-odometry", str(EXAMPLE), "--tum", str(path), "--sigma", "0.02",
                    "0.02", "0.01", "--first-frame-time", "10", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists()
    assert err.startswith(f"error: {path}:8: the quaternion qx qy qz qw has norm 5.")
    assert err.endswith(" not 1 (to 0.001): no rotation as TUM writes one; check the columns\n")
    # rounding: 3 decimals leave every norm within 1e-3 of 1 (here at most 8e-4), read as is
    rounded = ["# t x y z qx qy qz qw"]
    for ti, (x, y, yaw) in zip(t, poses):
        q = np.round(_quat(yaw, 0.0), 3)
        rounded.append(" ".join(repr(float(v)) for v in (ti, x, y, 0.0, *q)))
    path.write_text("\n".join(rounded) + "\n")
    log = read_tum(path)
    np.testing.assert_allclose(log.pose[:, 2], geo.wrap_angle(poses[:, 2]), atol=2e-3)


def test_the_shipped_wheel_log_reads_back_the_shipped_readings(tmp_path):
    """examples/students_wheel.tum (scripts/make_examples.py wheel-log: students_wheel.npz's
    readings dead-reckoned) added to the plain example gives those readings back."""
    wheel = load_sequence(EXAMPLE.parent / "students_wheel.npz")
    out = tmp_path / "mine_odo.npz"
    rc = data_main(["add-odometry", str(EXAMPLE), "--tum",
                    str(EXAMPLE.parent / "students_wheel.tum"), "--sigma",
                    *map(str, wheel.odometry_sigma), "--out", str(out)])
    assert rc == 0
    new = load_sequence(out)
    np.testing.assert_allclose(new.odometry, wheel.odometry, atol=1e-9)
    np.testing.assert_array_equal(new.odometry_sigma, wheel.odometry_sigma)
    # over the simulated file itself: the simulator's stored parameters go (they would be stale)
    assert "odometry_seed" in wheel.extras
    rc = data_main(["add-odometry", str(EXAMPLE.parent / "students_wheel.npz"), "--tum",
                    str(EXAMPLE.parent / "students_wheel.tum"), "--sigma", "0.03", "0.03",
                    "0.02", "--out", str(out)])
    assert rc == 0
    new = load_sequence(out)
    assert not any(k.startswith("odometry_") for k in new.extras)
    np.testing.assert_allclose(new.odometry, wheel.odometry, atol=1e-9)


MOT = EXAMPLE.parent / "students_25fps.mot.txt"
CAMERA = ["--fps", "25", "--intrinsics", "369.50", "369.50", "640", "360", "--image-size",
          "1280", "720", "--camera-height", "1.6"]


def _walk(t):
    """A smooth planar walk [x, y, yaw] at times t (s): no two steps alike."""
    t = np.asarray(t, dtype=np.float64)
    return np.stack([1.2 * t + 0.1 * t**2, 0.3 * np.sin(t), 0.2 * t + 0.05 * np.sin(3 * t)], 1)


def test_a_sequence_starting_after_the_video_is_said_and_first_frame_time_lines_it_up(
        tmp_path, capsys):
    # the tracker's first box is in MOT frame 26, 1 s into the video: by default that frame
    # sits at the log's first pose (as for the TUM files export writes, which start at the
    # first frame), and the command says so (it used to say nothing) with the time to give
    # for a log that started with the video
    rows = [r for r in MOT.read_text().splitlines()
            if r and not r.startswith("#") and int(r.split(",")[0]) > 25]
    (tmp_path / "late.txt").write_text("\n".join(rows) + "\n")
    seq_path = tmp_path / "late.npz"
    assert data_main(["import-mot", str(tmp_path / "late.txt"), *CAMERA, "--out",
                      str(seq_path)]) == 0
    seq = load_sequence(seq_path)
    assert int(seq.frame_ids[0]) == 26
    t_log = 7.0 + np.arange(int(seq.frame_ids[-1])) / 25.0  # MOT frames 1.. from 7.0 s
    _write_tum(tmp_path / "odo.tum", t_log, _walk(t_log))
    capsys.readouterr()
    out = tmp_path / "late_odo.npz"
    assert data_main(["add-odometry", str(seq_path), "--tum", str(tmp_path / "odo.tum"),
                      "--sigma", "0.02", "0.02", "0.01", "--out", str(out)]) == 0
    assert capsys.readouterr().err == (
        "note: the first box is in MOT frame 26, 1.000 s into the video, and that frame was put "
        "at the log's first pose (7.000 s); if the log started with the video, pass "
        "--first-frame-time 8.000\n")
    P = _walk(7.0 + (seq.frame_ids - 26) / 25.0)
    np.testing.assert_allclose(load_sequence(out).odometry, geo.pose_between(P[:-1], P[1:]),
                               atol=1e-9)
    # as the note says: the readings of MOT frames 26.. of a log that started with the video
    assert data_main(["add-odometry", str(seq_path), "--tum", str(tmp_path / "odo.tum"),
                      "--sigma", "0.02", "0.02", "0.01", "--first-frame-time", "8.000",
                      "--out", str(out)]) == 0
    assert capsys.readouterr().err == ""
    P = _walk(7.0 + (seq.frame_ids - 1) / 25.0)
    np.testing.assert_allclose(load_sequence(out).odometry, geo.pose_between(P[:-1], P[1:]),
                               atol=1e-9)


def test_out_over_the_log_is_refused_and_bad_stamps_get_a_hint(tmp_path, capsys):
    t = 10.0 + 0.1 * np.arange(50)
    log = _write_tum(tmp_path / "odo.tum", t, _walk(t - 10.0))
    before = log.read_text()
    rc = data_main(["add-odometry", str(EXAMPLE), "--tum", str(log), "--sigma", "0.02", "0.02",
                    "0.01", "--out", str(log)])
    assert rc == 2 and log.read_text() == before
    assert capsys.readouterr().err == (f"error: --out: {log} is also --tum, which it would "
                                       "overwrite; give another path\n")
    ms = 1e3 * np.arange(200) / 25.0  # 25 Hz, stamped in milliseconds (8 s of them)
    ms = np.r_[ms, ms[-1] + 40.0 * np.arange(1, 100_000, 1000)]
    with pytest.raises(FormatError, match=r"divide milliseconds by 1000"):
        read_tum(_write_tum(tmp_path / "ms.tum", ms, _walk(ms / 1e3)))
    hdr = tmp_path / "hdr.tum"
    hdr.write_text("timestamp tx ty tz qx qy qz qw\n" + "".join(before.splitlines(True)[1:]))
    with pytest.raises(FormatError, match=r"hdr.tum:1: not a number .*\(a header line\? start "
                                          r"it with '#'\)"):
        read_tum(hdr)
