"""MOTChallenge import / export: round trip, the main job on an import, one-line errors."""

from pathlib import Path

import numpy as np
import pytest

from hybrid_vb.data.cli import main as data_main
from hybrid_vb.data.mot import camera_intrinsics, import_mot, mot_to_sequence, read_mot, write_mot
from hybrid_vb.errors import ConfigError, FormatError
from hybrid_vb.sequence import load_result, load_sequence

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
STUDENTS = EXAMPLES / "students_noisy.npz"


def short_students(T=6):
    """The first T frames of the example, ground truth and never-seen tracks removed."""
    seq = load_sequence(STUDENTS).without_ground_truth()
    seq.boxes, seq.frame_ids = seq.boxes[:T], seq.frame_ids[:T]
    seen = seq.observed.any(0)
    seq.boxes, seq.track_ids = seq.boxes[:, seen], seq.track_ids[seen]
    return seq


def camera_of(seq):
    K = seq.intrinsics
    return dict(intrinsics=camera_intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2]),
                image_size=tuple(int(v) for v in seq.image_size),
                camera_height=seq.camera_height, pedestrian_height=seq.pedestrian_height)


def cli_args(seq):
    K = seq.intrinsics
    return ["--intrinsics", *(repr(float(v)) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2])),
            "--image-size", *(str(int(v)) for v in seq.image_size),
            "--camera-height", repr(seq.camera_height),
            "--pedestrian-height", repr(seq.pedestrian_height)]


def write(tmp_path, text, name="tracks.txt"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_round_trip_keeps_boxes_ids_and_frames_and_runs_the_main_job(tmp_path):
    from hybrid_vb.smooth import main as smooth_main

    seq = short_students()
    assert seq.observed.any(1).all()  # every frame has a box, so the span is the same
    txt = tmp_path / "tracks.txt"
    assert write_mot(seq, txt) == int(seq.observed.sum())
    out = tmp_path / "imported.npz"
    # students' frame numbers step by 10 per 0.4 s frame: 25 fps, every 10th frame
    back, table = import_mot(txt, out, fps=10 / seq.dt, frame_step=10, **camera_of(seq))
    assert table.n_rows == int(seq.observed.sum()) and table.n_dropped == 0
    got = load_sequence(out)
    assert got.dt == pytest.approx(seq.dt, rel=1e-12)
    np.testing.assert_array_equal(got.track_ids, seq.track_ids)
    np.testing.assert_array_equal(got.frame_ids, seq.frame_ids)
    np.testing.assert_array_equal(got.observed, seq.observed)
    np.testing.assert_allclose(got.boxes, seq.boxes, atol=1e-6, rtol=0)
    np.testing.assert_array_equal(got.intrinsics, seq.intrinsics)
    np.testing.assert_array_equal(got.image_size, seq.image_size)
    assert (got.camera_height, got.pedestrian_height) == (seq.camera_height,
                                                          seq.pedestrian_height)
    assert not got.has_ground_truth and str(got.extras["source_file"]) == str(txt)

    res_path = tmp_path / "r.npz"
    assert smooth_main([str(out), "--quiet", "--out", str(res_path)]) == 0
    res = load_result(res_path)
    assert res.camera.shape == (seq.T, 3)
    np.testing.assert_array_equal(res.track_ids, seq.track_ids)
    assert np.isfinite(res.positions[got.observed]).all()


def test_consecutive_frames_give_dt_one_over_fps_and_nan_frames_fill_gaps(tmp_path):
    seq = short_students()
    seq.frame_ids = np.arange(1, seq.T + 1)
    txt = tmp_path / "t.txt"
    write_mot(seq, txt)
    back, _ = import_mot(txt, tmp_path / "a.npz", fps=1 / seq.dt, **camera_of(seq))
    assert back.dt == pytest.approx(seq.dt) and back.T == seq.T
    np.testing.assert_array_equal(back.frame_ids, seq.frame_ids)
    np.testing.assert_allclose(back.boxes, seq.boxes, atol=1e-6, rtol=0)
    # without frame_ids, frame = t + 1
    seq.frame_ids = None
    write_mot(seq, txt)
    assert txt.read_text().splitlines()[0].startswith("1,")
    # students' numbering (step 10) read frame by frame: every frame in between, all NaN
    seq = short_students()
    write_mot(seq, txt)
    back, _ = import_mot(txt, tmp_path / "b.npz", fps=25.0, **camera_of(seq))
    np.testing.assert_array_equal(back.frame_ids, np.arange(seq.frame_ids[0],
                                                            seq.frame_ids[-1] + 1))
    np.testing.assert_allclose(back.boxes[::10], seq.boxes, atol=1e-6, rtol=0)
    empty = np.ones(back.T, bool)
    empty[::10] = False
    assert np.isnan(back.boxes[empty]).all()
    assert back.dt == 1 / 25.0


def test_whitespace_six_columns_comments_and_sorted_ids(tmp_path):
    p = write(tmp_path, "# a comment\n\n3 7 10 20 5 10\n1 2 1.5 2.5 3 4 0.9\n"
                        "1, 7, 11, 21, 5, 10, 1, -1, -1, -1\n")
    t = read_mot(p)
    assert t.n_rows == 3 and list(t.lines) == [3, 4, 5]
    seq = mot_to_sequence(t, fps=10.0, intrinsics=camera_intrinsics(500, 500, 320, 240),
                          image_size=(640, 480), camera_height=1.5)
    np.testing.assert_array_equal(seq.track_ids, [2, 7])
    np.testing.assert_array_equal(seq.frame_ids, [1, 2, 3])
    np.testing.assert_array_equal(seq.boxes[0, 0], [1.5, 2.5, 4.5, 6.5])
    np.testing.assert_array_equal(seq.boxes[2, 1], [10, 20, 15, 30])
    assert np.isnan(seq.boxes[1]).all() and np.isnan(seq.boxes[2, 0]).all()
    assert seq.pedestrian_height == 1.7 and seq.dt == 0.1


def test_min_conf_drops_rows_and_counts_them(tmp_path, capsys):
    p = write(tmp_path, "1,1,10,10,5,5,0.9\n1,2,20,10,5,5,0.2\n2,1,11,10,5,5,0.8\n"
                        "2,2,21,10,5,5,0.95\n3,2,22,10,5,5,0.1\n")
    t = read_mot(p, min_conf=0.5)
    assert (t.n_rows, t.n_dropped, len(t.frames)) == (5, 2, 3)
    assert sorted(zip(t.frames.tolist(), t.ids.tolist())) == [(1, 1), (2, 1), (2, 2)]
    out = tmp_path / "s.npz"
    args = ["import-mot", str(p), "--fps", "2.5", "--intrinsics", "500", "500", "320", "240",
            "--image-size", "640", "480", "--camera-height", "1.5", "--out", str(out)]
    assert data_main(args + ["--min-conf", "0.5"]) == 0
    text = capsys.readouterr().out
    assert "2 frames" in text and "2 tracks" in text and "3 boxes" in text
    assert "2 low-confidence rows dropped" in text and str(out) in text
    assert load_sequence(out).T == 2  # frame 3 only had a dropped row
    with pytest.raises(FormatError, match=r"all 5 rows have conf < 0\.99"):
        read_mot(p, min_conf=0.99)


def test_import_warns_of_a_rate_smooth_will_refuse(tmp_path, capsys):
    """At 7 fps no frame lies near every 0.4 s network step: the import still writes the
    file but warns, in one line, with the reason smooth will give; at 2.5 fps no warning."""
    rows = "".join(f"{f},1,{100 + f},300,40,100\n" for f in range(1, 31))  # feet below cy
    p = write(tmp_path, rows)
    base = ["import-mot", str(p), "--intrinsics", "500", "500", "320", "240", "--image-size",
            "640", "480", "--camera-height", "1.5"]
    assert data_main(base + ["--fps", "7", "--out", str(tmp_path / "a.npz")]) == 0
    err = capsys.readouterr().err.strip()
    assert err.startswith("warning: smooth will refuse this file: ") and "\n" not in err, err
    assert "key 'dt'" in err and "miss the network's steps" in err
    assert (tmp_path / "a.npz").is_file()
    assert data_main(base + ["--fps", "2.5", "--out", str(tmp_path / "b.npz")]) == 0
    assert "warning" not in capsys.readouterr().err


ROW = "1,1,10,10,5,5,1,-1,-1,-1"


@pytest.mark.parametrize("bad, what", [
    ("1,1,10,abc,5,5", "not a number"),
    ("1,1,10,10,5", "at least 6 columns"),
    ("1,1,10,10,5,5,1,-1,-1,-1,7", "at most 10 columns"),
    ("0,1,10,10,5,5", "frame must be >= 1"),
    ("1.5,1,10,10,5,5", "'frame' must be an integer"),
    ("2,1.25,10,10,5,5", "'id' must be an integer, got '1.25'"),
    ("2,9007199254740993,10,10,5,5", "'id' is '9007199254740993': at most 9007199254740991"),
    ("2,1,10,10,0,5", "must be > 0"),
    ("2,1,10,10,5,-3", "must be > 0"),
    ("2,1,nan,10,5,5", "must be finite"),
    ("2,1,10,inf,5,5", "must be finite"),
    ("2,1,10,10,5,5,1e999", "must be finite"),
    (ROW, "frame 1, id 1 already has a box on line 2"),
    ("1,,10,10,5,5", "not a number"),
])
def test_malformed_rows_are_one_line_errors_with_the_line_number(tmp_path, bad, what):
    p = write(tmp_path, f"# header\n{ROW}\n{bad}\n2,2,10,10,5,5\n")
    with pytest.raises(FormatError) as exc:
        read_mot(p)
    msg = str(exc.value)
    assert f"{p}: line 3: " in msg and what in msg and "\n" not in msg


@pytest.mark.parametrize("text, what", [
    ("", "no rows"),
    ("# only a comment\n\n", "no rows"),
    ("1,1,10,10,5,5\n1,2,20,10,5,5\n", "a sequence needs rows in at least 2 frames"),
])
def test_empty_or_single_frame_files(tmp_path, text, what):
    p = write(tmp_path, text)
    with pytest.raises(FormatError, match=what) as exc:
        import_mot(p, tmp_path / "s.npz", fps=1.0, intrinsics=camera_intrinsics(1, 1, 0, 0),
                   image_size=(10, 10), camera_height=1.0)
    assert "\n" not in str(exc.value) and str(p) in str(exc.value)
    assert not (tmp_path / "s.npz").exists()


def test_frames_off_the_step_grid_and_missing_files(tmp_path):
    p = write(tmp_path, "1,1,10,10,5,5\n11,1,10,10,5,5\n15,1,10,10,5,5\n")
    with pytest.raises(FormatError, match=r"line 3: frame 15 is not on the --frame-step 10"):
        mot_to_sequence(read_mot(p), fps=25.0, intrinsics=camera_intrinsics(1, 1, 0, 0),
                        image_size=(10, 10), camera_height=1.0, frame_step=10)
    with pytest.raises(FormatError, match="no such file"):
        read_mot(tmp_path / "missing.txt")


@pytest.mark.parametrize("change, name", [
    ({"fps": 0.0}, "--fps"), ({"fps": float("nan")}, "--fps"),
    ({"image_size": (0, 480)}, "--image-size"),
    ({"camera_height": -1.0}, "--camera-height"),
    ({"pedestrian_height": 0.0}, "--pedestrian-height"),
    ({"frame_step": 0}, "--frame-step"),
])
def test_bad_arguments_name_the_argument(tmp_path, change, name):
    p = write(tmp_path, "1,1,10,10,5,5\n2,1,10,10,5,5\n")
    kw = dict(fps=10.0, intrinsics=camera_intrinsics(500, 500, 320, 240), image_size=(640, 480),
              camera_height=1.5) | change
    with pytest.raises(ConfigError, match=name):
        import_mot(p, tmp_path / "s.npz", **kw)
    with pytest.raises(ConfigError, match="--intrinsics FX"):
        camera_intrinsics(0, 500, 320, 240)
    with pytest.raises(ConfigError, match="--intrinsics FY"):
        camera_intrinsics(500, -1, 320, 240)


def test_cli_malformed_file_is_exit_2_and_one_error_line(tmp_path, capsys):
    p = write(tmp_path, "1,1,10,10,5,5\n\n2,1,10,10,five,5\n")
    base = ["import-mot", str(p), "--intrinsics", "500", "500", "320", "240", "--image-size",
            "640", "480", "--camera-height", "1.5", "--out", str(tmp_path / "s.npz")]
    assert data_main(base + ["--fps", "10"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err
    assert "line 3" in err and "bb_width" in err and str(p) in err
    assert data_main(base + ["--fps", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --fps") and err.count("\n") == 1
    assert data_main(["import-mot", str(tmp_path / "nope.txt"), *base[2:], "--fps", "1"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_cli_export_then_import(tmp_path, capsys):
    seq = short_students()
    src = tmp_path / "s.npz"
    from hybrid_vb.sequence import save_sequence

    save_sequence(seq, src)
    txt, back = tmp_path / "t.txt", tmp_path / "b.npz"
    assert data_main(["export-mot", str(src), "--out", str(txt)]) == 0
    assert f"wrote {int(seq.observed.sum())} boxes" in capsys.readouterr().out
    assert data_main(["import-mot", str(txt), "--fps", "25", "--frame-step", "10",
                      *cli_args(seq), "--out", str(back)]) == 0
    got = load_sequence(back)
    np.testing.assert_allclose(got.boxes, seq.boxes, atol=1e-6, rtol=0)
    np.testing.assert_array_equal(got.frame_ids, seq.frame_ids)
    # frame numbers below 1 cannot be written
    seq.frame_ids = seq.frame_ids - seq.frame_ids[0]
    save_sequence(seq, src)
    assert data_main(["export-mot", str(src), "--out", str(txt)]) == 2
    assert "numbered from 1" in capsys.readouterr().err
    assert data_main(["export-mot", str(src), "--out", str(txt), "--frame-offset", "1"]) == 0


def test_import_and_validate_say_what_smooth_will_do_with_the_boxes(tmp_path, capsys):
    """Boxes above the horizon (cy 240: their feet at row 15) are all unusable: the import
    warns that smooth will refuse the file and validate calls it UNUSABLE (exit 2); with half
    of them below, both say how many smooth drops and validate passes."""
    high = "".join(f"{f},1,{10 + f},10,5,5\n" for f in range(1, 31))
    mixed = high + "".join(f"{f},2,{100 + f},300,40,100\n" for f in range(1, 31))
    base = ["--fps", "2.5", "--intrinsics", "500", "500", "320", "240", "--image-size", "640",
            "480", "--camera-height", "1.5"]
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    assert data_main(["import-mot", str(write(tmp_path, high)), *base, "--out", str(a)]) == 0
    err = capsys.readouterr().err
    assert "warning: smooth will refuse this file: " in err and "none of the 30 boxes" in err
    assert data_main(["import-mot", str(write(tmp_path, mixed)), *base, "--out", str(b)]) == 0
    err = capsys.readouterr().err
    assert "smooth drops 30 of 60 boxes as unusable (30 not below the horizon)" in err, err
    assert data_main(["validate", str(a), str(b)]) == 2
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"UNUSABLE {a}: key 'boxes': none of the 30 boxes is usable")
    assert out[1].startswith(f"ok {b}") and "smooth drops 30 of 60" in out[2]


def test_import_notes_a_long_run_of_frames_without_a_box(tmp_path, capsys):
    """A stray row at frame 200 of a 10-frame walk (25 fps): 189 empty frames, 7.6 s, noted."""
    rows = "".join(f"{f},1,{100 + f},300,40,100\n" for f in range(1, 11)) + "200,1,100,300,40,100\n"
    base = ["--fps", "25", "--intrinsics", "500", "500", "320", "240", "--image-size", "640",
            "480", "--camera-height", "1.5"]
    assert data_main(["import-mot", str(write(tmp_path, rows)), *base, "--out",
                      str(tmp_path / "a.npz")]) == 0
    assert "note: 189 frames in a row (11..199, 7.6 s) have no box" in capsys.readouterr().err
    assert data_main(["import-mot", str(write(tmp_path, rows[:-22])), *base, "--out",
                      str(tmp_path / "b.npz")]) == 0
    assert "have no box" not in capsys.readouterr().err


def test_a_file_numbered_from_0_is_refused_with_a_hint_and_read_with_frame_offset(tmp_path,
                                                                                   capsys):
    rows = "".join(f"{f},1,{100 + 3 * f},300,40,100\n{f},2,{300 - 2 * f},310,40,100\n"
                   for f in range(0, 12))
    base = ["--fps", "2.5", "--intrinsics", "500", "500", "320", "240", "--image-size", "640",
            "480", "--camera-height", "1.5"]
    src, out = write(tmp_path, rows), tmp_path / "s.npz"
    assert data_main(["import-mot", str(src), *base, "--out", str(out)]) == 2
    assert capsys.readouterr().err == (
        f"error: {src}: line 1: frame must be >= 1 (MOT frames are numbered from 1), got 0 "
        "(a file numbered from 0? --frame-offset 1)\n")
    assert not out.exists()
    assert data_main(["import-mot", str(src), *base, "--frame-offset", "1", "--out",
                      str(out)]) == 0
    seq = load_sequence(out)
    np.testing.assert_array_equal(seq.frame_ids, np.arange(1, 13))
    np.testing.assert_array_equal(seq.boxes[0, :, 0], [100.0, 300.0])
    assert data_main(["import-mot", str(src), *base, "--frame-offset", "-1", "--out",
                      str(out)]) == 2
    assert "got -1 with --frame-offset -1" in capsys.readouterr().err
