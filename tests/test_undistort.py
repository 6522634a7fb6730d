"""hybrid_vb.undistort: OpenCV's lens model on pixels (a closed form, the round trip) and on
boxes (the bounding box of a person's curved outline, undone), then through import-mot, the
stream and the estimator."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mot_inputs import import_mot_argv  # tests/mot_inputs.py

from hybrid_vb import geometry as geo
from hybrid_vb.sequence import load_sequence
from hybrid_vb.undistort import (
    check_distortion,
    distort_boxes,
    distort_pixels,
    undistort_boxes,
    undistort_pixels,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
K = np.array([[369.5, 0.0, 640.0], [0.0, 371.0, 360.0], [0.0, 0.0, 1.0]])
LENSES = ([-0.3, 0.1, 0.0, 0.0, 0.0], [-0.1, 0.01, 0.001, -0.001, 0.002], [0.05, 0.0, 0.0, 0.0])


def test_the_model_in_closed_form():
    # k1 alone: x_d = x (1 + k1 r^2); p1 alone: x_d = x + 2 p1 x y, y_d = y + p1 (r^2 + 2 y^2)
    x, y = 0.4, -0.3
    r2 = x * x + y * y
    uv = np.array([640 + 369.5 * x, 360 + 371.0 * y])
    got = distort_pixels(uv, K, [-0.2, 0, 0, 0])
    np.testing.assert_allclose(got, [640 + 369.5 * x * (1 - 0.2 * r2),
                                     360 + 371.0 * y * (1 - 0.2 * r2)], atol=1e-12)
    got = distort_pixels(uv, K, [0, 0, 0.01, 0, 0])
    np.testing.assert_allclose(got, [640 + 369.5 * (x + 0.02 * x * y),
                                     360 + 371.0 * (y + 0.01 * (r2 + 2 * y * y))], atol=1e-12)
    assert check_distortion([1, 2, 3, 4]).coeffs == (1, 2, 3, 4, 0)
    for bad in ([1, 2, 3], [1, 2, 3, 4, 5, 6], [0, 0, np.nan, 0], "x"):
        with pytest.raises(ValueError, match="distortion must be 4 or 5"):
            check_distortion(bad)


@pytest.mark.parametrize("d", LENSES)
def test_pixels_round_trip(d):
    rng = np.random.default_rng(2)
    uv = np.c_[rng.uniform(0, 1280, 500), rng.uniform(0, 720, 500)]
    np.testing.assert_allclose(undistort_pixels(distort_pixels(uv, K, d), K, d), uv, atol=1e-8)


@pytest.mark.parametrize("d", LENSES)
def test_boxes_of_people_come_back(d):
    rng = np.random.default_rng(4)
    ground = np.c_[rng.uniform(2, 15, 300), rng.uniform(-6, 6, 300)]
    pinhole = geo.box_from_ground(ground, rng.uniform(1.5, 1.9, 300), 0.5, 1.6, K)
    pinhole = pinhole[(pinhole[:, 0] > 0) & (pinhole[:, 2] < 1280) & (pinhole[:, 1] > 0)
                      & (pinhole[:, 3] < 720)]
    seen = distort_boxes(pinhole, K, d)
    # the forward model against a dense outline (1,000 points a side)
    s = np.linspace(0, 1, 1000)
    b = pinhole[0]
    across, down = b[0] + s * (b[2] - b[0]), b[1] + s * (b[3] - b[1])
    outline = np.concatenate([np.c_[across, np.full_like(s, v)] for v in b[[1, 3]]]
                             + [np.c_[np.full_like(s, u), down] for u in b[[0, 2]]])
    dense = distort_pixels(outline, K, d)
    np.testing.assert_allclose(seen[0], [*dense.min(0), *dense.max(0)], atol=0.01)
    assert np.abs(seen - pinhole).max() > 10  # the lens moves boxes by pixels
    np.testing.assert_allclose(undistort_boxes(seen, K, d), pinhole, atol=1e-6)
    assert np.isnan(undistort_boxes(np.full((2, 4), np.nan), K, d)).all()


def test_the_estimator_import_mot_and_the_stream(tmp_path, capsys):
    """The example seen through a strong barrel lens: undistorted, the estimate is the pinhole
    camera's; read as a pinhole, worse. import-mot --distortion and the stream the same."""
    from hybrid_vb import OnlineEstimator
    from hybrid_vb.data.cli import main as data_main
    from hybrid_vb.data.mot import write_mot
    from hybrid_vb.metrics import error_terms, summarize
    from hybrid_vb.sequence import load_result, save_sequence
    from hybrid_vb.smooth import main as smooth_main

    d = [-0.3, 0.1, 0.0, 0.0, 0.0]
    seq = load_sequence(EXAMPLES / "hotel_ideal.npz").first_frames(10)
    raw = distort_boxes(seq.boxes, seq.intrinsics, d)
    dx = {}
    for name, boxes in (("pinhole", seq.boxes),
                        ("undistorted", undistort_boxes(raw, seq.intrinsics, d)),
                        ("as if pinhole", raw)):
        src = save_sequence(replace(seq, boxes=boxes), tmp_path / f"{name}.npz")
        assert smooth_main([str(src), "--quiet", "--out", str(tmp_path / "r.npz")]) == 0
        res = load_result(tmp_path / "r.npz")
        dx[name] = summarize([error_terms(seq, res.camera, res.positions, "rollout")])["dx"]
    assert dx["undistorted"] == pytest.approx(dx["pinhole"], abs=1e-6), dx
    assert dx["as if pinhole"] > dx["pinhole"] + 0.05, dx
    # import-mot --distortion
    write_mot(replace(seq, boxes=raw), tmp_path / "t.txt")
    argv = import_mot_argv(seq, tmp_path / "t.txt", tmp_path / "s.npz")
    assert data_main(argv + ["--distortion", *map(str, d)]) == 0
    assert "boxes undistorted" in capsys.readouterr().out
    got = load_sequence(tmp_path / "s.npz")
    keep = np.isfinite(seq.boxes).all(-1).any(0)
    np.testing.assert_allclose(got.boxes, seq.boxes[:, keep], atol=1e-6, equal_nan=True)
    np.testing.assert_allclose(got.extras["undistorted_coeffs"], d)
    assert data_main(argv + ["--distortion", "0.1", "0.2"]) == 2
    assert "--distortion must be 4 or 5" in capsys.readouterr().err
    # the stream
    args = (seq.intrinsics, tuple(seq.image_size), seq.camera_height)
    plain, lens = OnlineEstimator(*args), OnlineEstimator(*args, distortion=d)
    for t in range(4):
        seen = np.isfinite(seq.boxes[t]).all(-1)
        ids = [int(i) for i in seq.track_ids[seen]]
        a = plain.update(dict(zip(ids, seq.boxes[t, seen])), 0.4 * t)
        b = lens.update(dict(zip(ids, raw[t, seen])), 0.4 * t)
        np.testing.assert_allclose(b.camera, a.camera, atol=1e-6)


def test_the_fisheye_model():
    """OpenCV's cv2.fisheye: with k = 0 the equidistant projection itself (a ray 45 deg off the
    axis recorded at radius pi/4), the round trip, and boxes back."""
    from hybrid_vb.undistort import fisheye, max_valid_radius

    lens = fisheye([0.0, 0.0, 0.0, 0.0])
    x = 1 / math.sqrt(2)
    got = distort_pixels(np.array([640 + 369.5 * x, 360 + 371.0 * x]), K, lens)
    np.testing.assert_allclose(got, [640 + 369.5 * x * math.pi / 4,
                                     360 + 371.0 * x * math.pi / 4], atol=1e-9)
    lens = fisheye([-0.01, 0.002, 0.0, 0.0])
    th = math.atan(0.5)
    thd = th * (1 - 0.01 * th**2 + 0.002 * th**4)
    np.testing.assert_allclose(distort_pixels(np.array([640 + 369.5 * 0.5, 360.0]), K, lens),
                               [640 + 369.5 * thd, 360.0], atol=1e-9)
    assert max_valid_radius(lens) == math.inf
    rng = np.random.default_rng(9)
    uv = np.c_[rng.uniform(0, 1280, 300), rng.uniform(0, 720, 300)]
    np.testing.assert_allclose(undistort_pixels(distort_pixels(uv, K, lens), K, lens), uv,
                               atol=1e-8)
    ground = np.c_[rng.uniform(2, 15, 100), rng.uniform(-5, 5, 100)]
    pinhole = geo.box_from_ground(ground, 1.7, 0.5, 1.6, K)
    seen = distort_boxes(pinhole, K, lens)
    assert np.abs(seen - pinhole).max() > 50
    np.testing.assert_allclose(undistort_boxes(seen, K, lens), pinhole, atol=1e-6)
    for bad in ([1, 2, 3], [0, 0, 0, np.inf]):
        with pytest.raises(ValueError, match="fisheye must be 4"):
            fisheye(bad)


def test_import_mot_fisheye(tmp_path, capsys):
    from hybrid_vb.data.cli import main as data_main
    from hybrid_vb.data.mot import write_mot
    from hybrid_vb.undistort import fisheye

    seq = load_sequence(EXAMPLES / "hotel_ideal.npz").first_frames(5)
    k = [-0.01, 0.002, 0.0, 0.0]
    write_mot(replace(seq, boxes=distort_boxes(seq.boxes, seq.intrinsics, fisheye(k))),
              tmp_path / "t.txt")
    argv = import_mot_argv(seq, tmp_path / "t.txt", tmp_path / "s.npz")
    assert data_main(argv + ["--fisheye", *map(str, k)]) == 0
    got = load_sequence(tmp_path / "s.npz")
    keep = np.isfinite(seq.boxes).all(-1).any(0)
    np.testing.assert_allclose(got.boxes, seq.boxes[:, keep], atol=1e-6, equal_nan=True)
    assert str(got.extras["undistorted_model"]) == "fisheye"
    capsys.readouterr()
    assert data_main(argv + ["--fisheye", *map(str, k), "--distortion", "0", "0", "0", "0"]) == 2
    assert "two lens models: give one" in capsys.readouterr().err


def test_edge_boxes_of_a_lens_are_kept_and_boxes_outside_its_image_left_out(tmp_path, capsys):
    """The outside clause is the camera's own image's: a box inside the 1280 x 720 frame near
    its edge undistorts beyond u = 1280 and is kept (it used to be dropped as "wholly outside
    the image"); a box the lens drew wholly outside the frame is left out, by import-mot and by
    the stream alike."""
    from hybrid_vb import OnlineEstimator
    from hybrid_vb.data.cli import main as data_main
    from hybrid_vb.inputs import unusable_boxes

    d = [-0.1, 0.01, 0.0, 0.0]
    edge = np.array([1230.0, 300.0, 1270.0, 420.0])  # drawn inside the frame, by its edge
    gone = np.array([1300.0, 300.0, 1340.0, 420.0])  # drawn beyond u = 1280
    assert undistort_boxes(edge, K, d)[0] > 1280  # the pinhole image reaches beyond the frame
    rows = []
    for f in range(1, 6):
        rows += [f"{f},1,{edge[0] - 5 * f},{edge[1]},40,120,1,-1,-1,-1",
                 f"{f},2,{gone[0]},{gone[1]},40,120,1,-1,-1,-1",
                 f"{f},3,{600 + 5 * f},{300},40,120,1,-1,-1,-1"]
    (tmp_path / "t.txt").write_text("\n".join(rows) + "\n")
    cam = ["--fps", "2.5", "--intrinsics", "369.5", "371", "640", "360", "--image-size", "1280",
           "720", "--camera-height", "1.6"]
    out = tmp_path / "s.npz"
    assert data_main(["import-mot", str(tmp_path / "t.txt"), *cam, "--distortion",
                      *map(str, d), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "5 boxes wholly outside the 1280 x 720 image left out" in err
    assert "smooth drops" not in err
    seq = load_sequence(out)
    assert int(seq.extras["mot_dropped_outside"]) == 5
    assert np.isfinite(seq.boxes[:, 0]).all() and np.isnan(seq.boxes[:, 1]).all()
    assert (seq.boxes[:, 0, 0] > 1280).any() and unusable_boxes(seq, False).count == 0
    # ... and smooth estimates that track (its file path feeds the stream, which once dropped
    # it again, silently, judging the moved boxes by the frame)
    from hybrid_vb.sequence import load_result
    from hybrid_vb.smooth import main as smooth_main

    assert smooth_main([str(out), "--quiet", "--out", str(tmp_path / "r.npz")]) == 0
    res = load_result(tmp_path / "r.npz")
    assert np.isfinite(res.positions[:, 0]).all() and not res.extras["dropped_boxes"].any()
    # without the lens the file is judged in its image, as before
    assert data_main(["import-mot", str(tmp_path / "t.txt"), *cam, "--out", str(out)]) == 0
    assert "smooth drops 5 of 15 boxes as unusable (5 wholly outside the image)" in \
        capsys.readouterr().err
    # the lens step's own count leaves out the boxes already left out as outside
    assert data_main(["import-mot", str(tmp_path / "t.txt"), *cam, "--distortion", "0", "0",
                      "0", "0", "--out", str(out)]) == 0
    said = capsys.readouterr()
    assert "5 boxes wholly outside" in said.err and "dropped: beyond" not in said.out
    assert data_main(["import-mot", str(tmp_path / "t.txt"), *cam, "--distortion", "-2", "0",
                      "0", "0", "--out", str(out)]) == 0
    lost = load_sequence(out)
    assert int(lost.observed.sum()) == 5  # of the 10 drawn inside the frame
    assert "(5 of 10 dropped: beyond where the lens model" in capsys.readouterr().out
    # the stream: the same two boxes through OnlineEstimator(distortion=)
    est = OnlineEstimator(K, (1280, 720), 1.6, distortion=d)
    e = est.update({1: edge, 2: gone, 3: np.array([600.0, 300.0, 640.0, 420.0])}, 0.0)
    assert e.dropped == (2,) and set(e.positions) == {1, 3}


def test_a_box_the_bottom_border_cut_stays_cut_once_levelled(tmp_path, monkeypatch):
    """A camera pitched 4 deg down: a box whose bottom is on the frame's bottom row (a person
    cut by the border) is levelled to a bottom near row 774, where the estimator would read it
    as feet. Judged before levelling, it stays a cut box: no height sample from it, live and
    through import-mot + smooth (``bottom_cut``)."""
    from hybrid_vb import OnlineEstimator
    from hybrid_vb.data.cli import main as data_main
    from hybrid_vb.level import level_boxes
    from hybrid_vb.smooth import main as smooth_main
    from hybrid_vb.track_heights import TrackHeights

    pitch = math.radians(4.0)
    cut_box = np.array([600.0, 420.0, 660.0, 720.0])
    whole = np.array([300.0, 330.0, 330.0, 420.0])
    assert abs(level_boxes(cut_box[None], K, pitch, 0.0)[0, 3] - 720) > 20  # off the border
    seen = []
    real = TrackHeights.observe

    def spy(self, n, box, cut=None):
        seen.append((float(box[3]), cut))
        return real(self, n, box, cut)

    monkeypatch.setattr(TrackHeights, "observe", spy)
    est = OnlineEstimator(K, (1280, 720), 1.6, pitch=pitch)
    est.update({1: cut_box, 2: whole}, 0.0)
    assert sorted(c for _, c in seen) == [False, True]
    assert len(est._core.heights.samples) == 1  # the whole box's height only
    # the file path: import-mot --pitch 4 records the cut, smooth hands it on
    rows = [f"{f},1,{600 + 2 * f},420,60,300,1,-1,-1,-1\n{f},2,{300 - 2 * f},330,30,90,1,-1,-1,-1"
            for f in range(1, 6)]
    (tmp_path / "t.txt").write_text("\n".join(rows) + "\n")
    out = tmp_path / "s.npz"
    assert data_main(["import-mot", str(tmp_path / "t.txt"), "--fps", "2.5", "--intrinsics",
                      "369.5", "371", "640", "360", "--image-size", "1280", "720",
                      "--camera-height", "1.6", "--pitch", "4", "--out", str(out)]) == 0
    seq = load_sequence(out)
    np.testing.assert_array_equal(seq.extras["bottom_cut"], np.tile([True, False], (5, 1)))
    seen.clear()
    assert smooth_main([str(out), "--quiet", "--out", str(tmp_path / "r.npz")]) == 0
    assert seen and all(c is (v > 600) for v, c in seen)  # the cut one flagged each time
