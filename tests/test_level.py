"""hybrid_vb.level: a pitched camera's boxes moved to the level camera FORMAT.md needs,
against gtsam's own pinhole projection and a closed form, then through the whole estimator."""

import math
from pathlib import Path

import gtsam
import numpy as np
import pytest
from mot_inputs import import_mot_argv  # tests/mot_inputs.py

from hybrid_vb import geometry as geo
from hybrid_vb.level import (
    check_pitch,
    level_boxes,
    level_pixels,
    level_rotation,
    pitch_boxes,
)
from hybrid_vb.sequence import load_sequence

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
K = np.array([[369.5, 0.0, 640.0], [0.0, 371.0, 360.0], [0.0, 0.0, 1.0]])


def pitched_camera(pitch, intrinsics=K, roll=0.0):
    """gtsam's camera at the level camera's centre whose optical axis is ``pitch`` below the
    horizontal, rolled by ``roll`` about it (its x axis ``roll`` below the horizontal), with
    ``intrinsics``: built from its axes, not from level_rotation."""
    z = np.array([0.0, math.sin(pitch), math.cos(pitch)])  # optical frame: Y down
    x0 = np.array([1.0, 0.0, 0.0])
    y0 = np.cross(z, x0)
    x = math.cos(roll) * x0 + math.sin(roll) * y0
    R = np.column_stack([x, np.cross(z, x), z])
    return gtsam.PinholeCameraCal3_S2(gtsam.Pose3(gtsam.Rot3(R), np.zeros(3)),
                                      gtsam.Cal3_S2(intrinsics[0, 0], intrinsics[1, 1], 0.0,
                                                    intrinsics[0, 2], intrinsics[1, 2]))


def test_the_rotation_and_its_sign():
    p = math.radians(7.0)
    R = level_rotation(p)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(R, gtsam.Rot3.Rx(-p).matrix(), atol=1e-15)
    # a camera 1.6 m up, looking down at the ground point 5 m ahead, sees it at the centre
    down = math.atan2(1.6, 5.0)
    centre = level_pixels(K[:2, 2], K, down)
    np.testing.assert_allclose(centre, geo.box_from_ground(np.array([5.0, 0.0]), 0.0, 0.0, 1.6,
                                                           K)[2:], atol=1e-9)
    assert check_pitch(0.1) == 0.1
    for bad in (math.radians(31), float("nan"), "x"):
        with pytest.raises(ValueError, match="pitch"):
            check_pitch(bad)


@pytest.mark.parametrize("deg", [-8.0, -2.0, 3.0, 12.0])
def test_pixels_match_gtsams_projection(deg):
    rng = np.random.default_rng(3)
    cam = pitched_camera(math.radians(deg))
    level = gtsam.PinholeCameraCal3_S2(gtsam.Pose3(), cam.calibration())
    pts = np.c_[rng.uniform(-4, 4, 200), rng.uniform(-1, 1.6, 200), rng.uniform(2, 20, 200)]
    seen = np.array([cam.project(p) for p in pts])
    want = np.array([level.project(p) for p in pts])
    np.testing.assert_allclose(level_pixels(seen, K, math.radians(deg)), want, atol=1e-8)


def pitched_boxes(level, pitch, camera_height, intrinsics, roll=0.0):
    """The pitched camera's boxes of the segments whose level boxes are ``level [..., 4]``:
    each segment rebuilt from its level box (depth from the feet row, width, height), its four
    corners projected by gtsam's pitched camera, their bounding box."""
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    Z = fy * camera_height / (level[..., 3] - cy)
    X = (0.5 * (level[..., 0] + level[..., 2]) - cx) * Z / fx
    half_w = 0.5 * (level[..., 2] - level[..., 0]) * Z / fx
    top = (level[..., 1] - cy) * Z / fy  # Y of the head (down positive)
    bottom = (level[..., 3] - cy) * Z / fy
    cam = pitched_camera(pitch, intrinsics, roll)
    out = np.full(level.shape, np.nan)
    for idx in zip(*np.nonzero(np.isfinite(level).all(-1))):
        corners = np.array([cam.project(np.array([X[idx] + s * half_w[idx], y, Z[idx]]))
                            for s in (-1, 1) for y in (top[idx], bottom[idx])])
        out[idx] = [*corners.min(0), *corners.max(0)]
    return out


@pytest.mark.parametrize("deg", [-5.0, 4.0, 10.0])
def test_boxes_of_segments_come_back_level(deg):
    rng = np.random.default_rng(5)
    ground = np.c_[rng.uniform(3, 15, 100), rng.uniform(-5, 5, 100)]
    level = geo.box_from_ground(ground, rng.uniform(1.5, 1.9, 100), 0.5, 1.6, K)
    back = level_boxes(pitched_boxes(level, math.radians(deg), 1.6, K), K, math.radians(deg))
    # the pitched box's bottom middle is not the feet: moved as a point, it misses by pixels
    raw = pitched_boxes(level, math.radians(deg), 1.6, K)
    naive = level_pixels(np.c_[0.5 * (raw[:, 0] + raw[:, 2]), raw[:, 3]], K, math.radians(deg))
    assert np.abs(naive[:, 0] - 0.5 * (level[:, 0] + level[:, 2])).max() > 1.0 + abs(deg)
    np.testing.assert_allclose(back, level, atol=1e-8)  # exact for the segment model
    np.testing.assert_allclose(pitch_boxes(level, K, math.radians(deg)), raw, atol=1e-8)
    assert np.isnan(level_boxes(np.full((2, 4), np.nan), K, 0.1)).all()
    np.testing.assert_array_equal(level_boxes(level, K, 0.0), level)


def test_the_estimator_on_levelled_boxes_is_the_level_estimate(tmp_path):
    """The shipped example seen by a camera pitched 6 deg down: levelled, the smoother's
    estimate is the level camera's; read as if level, metres off (16.8 m against 0.88)."""
    from hybrid_vb.metrics import error_terms, summarize
    from hybrid_vb.sequence import load_result, save_sequence
    from hybrid_vb.smooth import main as smooth_main

    seq = load_sequence(EXAMPLES / "hotel_ideal.npz").first_frames(10)
    pitch = math.radians(6.0)
    raw = pitched_boxes(seq.boxes, pitch, seq.camera_height, seq.intrinsics)
    dx = {}
    for name, boxes in (("level", seq.boxes), ("levelled", level_boxes(raw, seq.intrinsics,
                                                                       pitch)),
                        ("as if level", raw)):
        seq.boxes = boxes
        src = save_sequence(seq, tmp_path / f"{name}.npz")
        assert smooth_main([str(src), "--quiet", "--out", str(tmp_path / "r.npz")]) == 0
        res = load_result(tmp_path / "r.npz")
        dx[name] = summarize([error_terms(seq, res.camera, res.positions, "rollout")])["dx"]
    assert dx["levelled"] == pytest.approx(dx["level"], abs=1e-6), dx  # the same boxes

    assert dx["as if level"] > dx["level"] + 0.2, dx


def _short_pitched(deg, T=6, roll=0.0):
    seq = load_sequence(EXAMPLES / "hotel_ideal.npz").first_frames(T)
    return seq, pitched_boxes(seq.boxes, math.radians(deg), seq.camera_height, seq.intrinsics,
                              roll=math.radians(roll))


def test_import_mot_levels_a_pitched_cameras_boxes(tmp_path, capsys):
    from dataclasses import replace

    from hybrid_vb.data.cli import main as data_main
    from hybrid_vb.data.mot import write_mot

    seq, raw = _short_pitched(5.0, roll=-7.0)
    write_mot(replace(seq, boxes=raw), tmp_path / "t.txt")
    argv = import_mot_argv(seq, tmp_path / "t.txt", tmp_path / "s.npz")
    assert data_main(argv + ["--pitch", "5", "--roll", "-7"]) == 0
    assert "boxes levelled from 5 deg of pitch and -7 of roll" in capsys.readouterr().out
    got = load_sequence(tmp_path / "s.npz")
    keep = np.isfinite(seq.boxes).all(-1).any(0)  # MOT has no row for a track never seen
    np.testing.assert_allclose(got.boxes, seq.boxes[:, keep], atol=1e-6, equal_nan=True)
    assert float(got.extras["levelled_pitch_deg"]) == 5.0
    assert float(got.extras["levelled_roll_deg"]) == -7.0
    assert data_main(argv + ["--pitch", "40"]) == 2
    assert capsys.readouterr().err.strip() == ("error: --pitch must be finite and within "
                                               "+-30 deg, got 40 deg")


def test_the_stream_levels_each_frame():
    """A fixed pitch and roll from the constructor, and an IMU's attitude varying per frame:
    the estimates are the level camera's."""
    from hybrid_vb import OnlineEstimator, StreamInputError

    seq, _ = _short_pitched(0.0)
    args = (seq.intrinsics, tuple(seq.image_size), seq.camera_height)
    p, r = math.radians(-4.0), math.radians(3.0)
    level = OnlineEstimator(*args)
    fixed = OnlineEstimator(*args, pitch=p, roll=r)
    moving = OnlineEstimator(*args, estimator=fixed.estimator)
    for t in range(seq.T):
        seen = np.isfinite(seq.boxes[t]).all(-1)
        ids = [int(i) for i in seq.track_ids[seen]]
        att = (p + 0.01 * t, r - 0.02 * t)  # the camera nods and sways
        a = level.update(dict(zip(ids, seq.boxes[t, seen])), 0.4 * t)
        b = fixed.update(dict(zip(ids, pitch_boxes(seq.boxes[t, seen], seq.intrinsics, p, r))),
                         0.4 * t)
        c = moving.update(dict(zip(ids, pitch_boxes(seq.boxes[t, seen], seq.intrinsics, *att))),
                          0.4 * t, attitude=att)
        for e in (b, c):
            np.testing.assert_allclose(e.camera, a.camera, atol=1e-6)
            for i in a.positions:
                np.testing.assert_allclose(e.positions[i], a.positions[i], atol=1e-6)
    with pytest.raises(StreamInputError, match="pitch must be finite and within"):
        OnlineEstimator(*args, pitch=1.0)
    with pytest.raises(StreamInputError, match="roll must be finite and within"):
        OnlineEstimator(*args, roll=float("nan"))
    steps = moving._clock.last
    with pytest.raises(StreamInputError, match="attitude must be"):
        moving.update({}, 10.0, attitude=0.1)
    with pytest.raises(StreamInputError, match="attitude roll must be finite"):
        moving.update({}, 10.0, attitude=(0.0, 2.0))
    assert moving._clock.last == steps  # refused: nothing changed


def test_roll_its_sign_and_gtsams_projection():
    p, r = math.radians(4.0), math.radians(9.0)
    R = level_rotation(p, r)
    np.testing.assert_allclose(R, (gtsam.Rot3.Rx(-p) * gtsam.Rot3.Rz(r)).matrix(), atol=1e-15)
    assert R[1, 0] > 0  # the camera's x axis below the horizontal (Y down)
    cam = pitched_camera(p, K, r)
    level = gtsam.PinholeCameraCal3_S2(gtsam.Pose3(), cam.calibration())
    rng = np.random.default_rng(8)
    pts = np.c_[rng.uniform(-4, 4, 100), rng.uniform(-1, 1.6, 100), rng.uniform(2, 20, 100)]
    seen = np.array([cam.project(q) for q in pts])
    np.testing.assert_allclose(level_pixels(seen, K, p, r),
                               np.array([level.project(q) for q in pts]), atol=1e-8)
    # the horizon (far points at the camera's height) rises to the right of the rolled image
    far = np.array([cam.project(np.array([x, 0.0, 1e4])) for x in (-100.0, 100.0)])
    assert far[1, 1] < far[0, 1]


@pytest.mark.parametrize("deg,roll", [(0.0, 6.0), (5.0, -10.0), (-3.0, 20.0)])
def test_rolled_boxes_come_back_level(deg, roll):
    rng = np.random.default_rng(6)
    ground = np.c_[rng.uniform(3, 15, 100), rng.uniform(-5, 5, 100)]
    level = geo.box_from_ground(ground, rng.uniform(1.5, 1.9, 100), 0.5, 1.6, K)
    level[3] = np.nan
    p, r = math.radians(deg), math.radians(roll)
    raw = pitched_boxes(level, p, 1.6, K, roll=r)
    np.testing.assert_allclose(pitch_boxes(level, K, p, r), raw, atol=1e-8, equal_nan=True)
    np.testing.assert_allclose(level_boxes(raw, K, p, r), level, atol=1e-6, equal_nan=True)
    # the pitch-only closed form is the same corner rule
    np.testing.assert_allclose(pitch_boxes(level, K, p, 1e-300), pitch_boxes(level, K, p),
                               atol=1e-8, equal_nan=True)


def test_boxes_no_rotation_can_give():
    """Levelling never raises: an absurd box comes back NaN (the stream drops it and says so),
    one too narrow for its roll keeps its corners' levelled bounding box."""
    from hybrid_vb import OnlineEstimator

    boxes = np.array([[1e30, 300, 1e31, 420], [600, 300, 600 + 1e-7, 420], [600, 300, 640, 420],
                      [np.inf, 1, 2, 3]])
    out = level_boxes(boxes, K, 0.05, 0.1)
    assert np.isnan(out[[0, 3]]).all() and np.isfinite(out[[1, 2]]).all()
    np.testing.assert_allclose(pitch_boxes(out[2], K, 0.05, 0.1), boxes[2], atol=1e-6)
    assert (out[1, 2] > out[1, 0]) and (out[1, 3] > out[1, 1])
    est = OnlineEstimator(K, (1280, 720), 1.6, pitch=0.05, roll=0.1)
    e = est.update({1: boxes[2], 8: boxes[0]}, 0.0)
    assert e.dropped == (8,) and list(e.positions) == [1]


def test_import_mot_with_each_frames_attitude(tmp_path, capsys):
    """An IMU's pitch and roll per frame (attitude file): the level boxes come back; a frame
    with boxes and no row, a bad row, and --attitude with --pitch are one-line errors."""
    from dataclasses import replace

    from hybrid_vb.data.cli import main as data_main
    from hybrid_vb.data.mot import write_mot

    seq, _ = _short_pitched(0.0)
    angles = np.c_[np.linspace(-3, 4, seq.T), np.linspace(5, -6, seq.T)]  # deg, per frame
    raw = np.stack([pitch_boxes(seq.boxes[t], seq.intrinsics, *np.radians(angles[t]))
                    for t in range(seq.T)])
    write_mot(replace(seq, boxes=raw), tmp_path / "t.txt")
    att = tmp_path / "att.csv"
    att.write_text("frame,pitch_deg,roll_deg\n" + "".join(
        f"{f},{float(a)!r},{float(b)!r}\n" for f, (a, b) in zip(seq.frame_ids, angles)))
    argv = import_mot_argv(seq, tmp_path / "t.txt", tmp_path / "s.npz")
    assert data_main(argv + ["--attitude", str(att)]) == 0
    assert "boxes levelled frame by frame" in capsys.readouterr().out
    got = load_sequence(tmp_path / "s.npz")
    keep = np.isfinite(seq.boxes).all(-1).any(0)
    np.testing.assert_allclose(got.boxes, seq.boxes[:, keep], atol=1e-6, equal_nan=True)
    np.testing.assert_allclose(got.extras["levelled_attitude_deg"], angles)
    att.write_text("".join(f"{f},0,0\n" for f in seq.frame_ids[:-1]))
    assert data_main(argv + ["--attitude", str(att)]) == 2
    assert (f"frame {seq.frame_ids[-1]} has boxes but no attitude row (--attitude: 1 frame "
            f"with boxes missing, its rows are frames {seq.frame_ids[0]}..{seq.frame_ids[-2]})"
            ) in capsys.readouterr().err
    # an attitude file numbered from 0 against MOT frames from 1: said so
    from hybrid_vb.data.attitude import level_by_frame
    from hybrid_vb.errors import FormatError

    box = np.array([[[600.0, 300.0, 640.0, 420.0]]] * 3)
    with pytest.raises(FormatError, match=r"frame 3 has boxes but no attitude row \(--attitude: "
                       r"1 frame with boxes missing, its rows are frames 0\.\.2\) \(numbered "
                       r"from 0\? MOT frames count from 1\)"):
        level_by_frame(box, np.array([1, 2, 3]), seq.intrinsics, {0: (0, 0), 1: (0, 0),
                                                                  2: (0, 0)}, "t.txt")
    att.write_text("1,0,0\n2,0,45\n")
    assert data_main(argv + ["--attitude", str(att)]) == 2
    assert capsys.readouterr().err.strip() == (f"error: {att}:2: roll 45 deg: must be finite "
                                               "and within +-30 deg")
    assert data_main(argv + ["--attitude", str(att), "--pitch", "2"]) == 2
    assert "no --pitch / --roll with it" in capsys.readouterr().err
