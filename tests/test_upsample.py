"""data upsample: a file's odometry split into sub-steps that compose to each reading, and every
input checked before the first file is written."""

import shutil
from pathlib import Path

import gtsam
import numpy as np
import pytest

from hybrid_vb.data.cli import main as data_main
from hybrid_vb.data.upsample import split_odometry
from hybrid_vb.framerate import keyframe_sequence, plan_keyframes
from hybrid_vb.sequence import load_sequence

WHEEL = Path(__file__).resolve().parents[1] / "examples" / "students_wheel.npz"


def test_the_sub_steps_compose_to_each_reading():
    odo = load_sequence(WHEEL).odometry.copy()
    odo[3] = [0.0, 0.0, 0.0]  # standing still
    odo[4] = [0.2, -0.1, 3.0]  # a sharp turn
    odo[5] = [0.4, 0.05, -3.1]
    odo[6, :2] = np.nan  # a gyroscope's reading
    odo[7] = np.nan  # no reading
    sigma = np.array([0.02, 0.03, 0.01])
    for factor in (2, 10):
        sub, sub_sigma = split_odometry(odo, sigma, factor)
        assert sub.shape == (len(odo) * factor, 3)
        np.testing.assert_allclose(np.sqrt(factor * sub_sigma**2), sigma, rtol=1e-12)
        for k, reading in enumerate(odo):
            steps = sub[k * factor:(k + 1) * factor]
            if k == 7:
                assert np.isnan(steps).all()
                continue
            if k == 6:
                assert np.isnan(steps[:, :2]).all()
                np.testing.assert_allclose(steps[:, 2].sum(), reading[2], atol=1e-12)
                continue
            assert (steps == steps[0]).all()  # one steady motion
            pose = gtsam.Pose2()
            for s in steps:
                pose = pose.compose(gtsam.Pose2(*s))
            err = gtsam.Pose2.Logmap(gtsam.Pose2(*reading).between(pose))
            assert np.abs(err).max() < 1e-9, (k, factor, err)


def test_upsample_keeps_the_odometry(tmp_path, capsys):
    """The upsampled file has odometry (it kept only the scalar odometry_* keys, claiming
    readings it lacked); taken back to the network's step it is the source's again."""
    src = load_sequence(WHEEL)
    assert data_main(["upsample", str(WHEEL), "--factor", "10", "--out", str(tmp_path)]) == 0
    fast = load_sequence(tmp_path / WHEEL.name)
    assert fast.T == (src.T - 1) * 10 + 1 and fast.odometry.shape == (fast.T - 1, 3)
    np.testing.assert_allclose(fast.odometry_sigma, src.odometry_sigma / np.sqrt(10))
    back = keyframe_sequence(fast, plan_keyframes(fast.dt, fast.T))
    np.testing.assert_allclose(back.odometry, src.odometry, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.odometry_sigma, src.odometry_sigma, rtol=1e-12)


def test_every_input_is_read_before_the_first_file_is_written(tmp_path, capsys):
    shutil.copy(WHEEL, tmp_path / "good.npz")
    (tmp_path / "trunc.npz").write_bytes(WHEEL.read_bytes()[:3000])
    out = tmp_path / "out"
    assert data_main(["upsample", str(tmp_path / "good.npz"), str(tmp_path / "trunc.npz"),
                      "--factor", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {tmp_path / 'trunc.npz'}: not a .npz archive")
    assert err.count("\n") == 1 and not out.exists()


@pytest.mark.parametrize("second", ["b/x.npz", "b"])  # named, or found in a folder
def test_inputs_of_the_same_name_are_said_to_share_it(tmp_path, capsys, second):
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        shutil.copy(WHEEL, tmp_path / d / "x.npz")
    out = tmp_path / "o"
    assert data_main(["upsample", str(tmp_path / "a" / "x.npz"), str(tmp_path / second),
                      "--factor", "2", "--out", str(out)]) == 2
    assert capsys.readouterr().err == (
        f"error: the inputs {tmp_path / 'a' / 'x.npz'} and {tmp_path / 'b' / 'x.npz'} share the "
        f"name x.npz: both would be written to {out / 'x.npz'}; upsample them into different "
        "--out folders\n")
    assert not out.exists()
