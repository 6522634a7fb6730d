"""data check-camera (hybrid_vb.data.camera_check): the pitch and the camera height the boxes
show, on rendered val sequences of a known camera, level and pitched."""

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb.data.camera_check import check_camera
from hybrid_vb.data.cli import main as data_main
from hybrid_vb.data.render import CameraConfig, RenderConfig, render_scene
from hybrid_vb.level import pitch_boxes
from hybrid_vb.sequence import load_sequence, save_sequence

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CAM = CameraConfig(image_width=960, image_height=540, hfov_deg=100.0, camera_height=1.3)


@pytest.fixture(scope="module")
def val_seqs():
    """Students val, noisy boxes (heights N(1.7, 0.07) m), one camera not the default."""
    return list(render_scene("students", "intra", "val",
                             RenderConfig(condition="noisy", camera=CAM), seed=0))


@pytest.mark.parametrize("deg,roll", [(0.0, 0.0), (2.0, 0.0), (-3.0, 0.0), (0.0, 6.0),
                                      (3.0, -4.0)])
def test_the_pitch_and_the_height_come_back(val_seqs, deg, roll):
    """A rolled camera read for a pitch alone would read pitched (6 deg of roll as 3.2 deg of
    pitch): the two are fitted together."""
    seqs = [replace(q, boxes=pitch_boxes(q.boxes, q.intrinsics, math.radians(deg),
                                         math.radians(roll)))
            for q in val_seqs]
    c = check_camera(seqs, bootstrap=10)
    assert c.n_tracks > 300
    assert abs(math.degrees(c.pitch) - deg) < max(4 * math.degrees(c.pitch_std), 0.15)
    assert abs(math.degrees(c.roll) - roll) < max(4 * math.degrees(c.roll_std), 0.15)
    assert math.degrees(c.pitch_std) < 0.3 and math.degrees(c.roll_std) < 0.3
    # the feet and heads are levelled as points: first order in the roll (1.4 % at 6 deg)
    assert abs(c.ratio - 1.3 / 1.7) < max(4 * c.ratio_std, 0.01 if roll == 0 else 0.02)
    K = seqs[0].intrinsics
    assert c.horizon_row == pytest.approx(K[1, 2] - K[1, 1] * math.tan(c.pitch))


def test_exact_boxes_give_the_pitch_exactly():
    seq = load_sequence(EXAMPLES / "hotel_ideal.npz")  # equal heights, exact boxes
    for deg in (0.0, 4.0):
        c = check_camera(replace(seq, boxes=pitch_boxes(seq.boxes, seq.intrinsics,
                                                        math.radians(deg))), bootstrap=5)
        assert math.degrees(c.pitch) == pytest.approx(deg, abs=1e-3)
        assert c.ratio == pytest.approx(seq.camera_height / seq.pedestrian_height, rel=1e-5)


def test_the_command(tmp_path, capsys, val_seqs):
    level, pitched = tmp_path / "level", tmp_path / "pitched"
    for q in val_seqs[:25]:
        save_sequence(q, level / f"{q.observer_id}.npz")
        save_sequence(replace(q, boxes=pitch_boxes(q.boxes, q.intrinsics, math.radians(3))),
                      pitched / f"{q.observer_id}.npz")
    assert data_main(["check-camera", str(level), "--bootstrap", "10"]) == 0
    out = capsys.readouterr().out
    assert "consistent with a level camera" in out and "the heights disagree" not in out
    assert data_main(["check-camera", str(pitched), "--bootstrap", "10"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"not level: re-import with --pitch (2\.[7-9]|3\.[0-3]) \(", out), out
    # a stated camera height 30 % off is named
    wrong = tmp_path / "wrong"
    for q in val_seqs[:25]:
        save_sequence(replace(q, camera_height=1.3 * 1.3), wrong / f"{q.observer_id}.npz")
    assert data_main(["check-camera", str(wrong), "--bootstrap", "10"]) == 0
    assert re.search(r"the heights disagree: a camera at 1\.(2[7-9]|3[0-3]) m",
                     capsys.readouterr().out)
    # errors: two cameras, no boxes
    other = load_sequence(EXAMPLES / "hotel_ideal.npz")
    save_sequence(other, level / "zz_other.npz")
    assert data_main(["check-camera", str(level)]) == 2
    assert "another camera than" in capsys.readouterr().err
    empty = replace(other, boxes=np.full_like(other.boxes, np.nan))
    save_sequence(empty, tmp_path / "empty.npz")
    assert data_main(["check-camera", str(tmp_path / "empty.npz")]) == 2
    assert "nothing to tell the camera from" in capsys.readouterr().err


def test_smooth_names_a_file_that_looks_pitched(tmp_path, capsys):
    from hybrid_vb.smooth import main as smooth_main

    seq = load_sequence(EXAMPLES / "students_noisy.npz").first_frames(10)
    for name, deg, warned in (("level", 0.0, False), ("pitched", 6.0, True)):
        src = save_sequence(replace(seq, boxes=pitch_boxes(seq.boxes, seq.intrinsics,
                                                           math.radians(deg))),
                            tmp_path / f"{name}.npz")
        assert smooth_main([str(src), "--quiet", "--refine", "off",
                            "--out", str(tmp_path / "r.npz")]) == 0
        err = capsys.readouterr().err
        assert (f"{name}.npz: its boxes look like a camera pitched" in err) == warned, err
        if warned:
            assert re.search(r"pitched [5-7]\.\d deg down \(or cy 360 should be \d+\)", err), err


def test_the_shipped_pitched_example(tmp_path, capsys):
    """examples/students_25fps_pitch4.mot.txt (the MOT example seen 4 deg down): check-camera
    finds the pitch, smooth names the file, and import-mot --pitch 4 gives the level example's
    boxes back (to the file's 0.001 px)."""
    from hybrid_vb.smooth import main as smooth_main

    cam = ["--fps", "25", "--intrinsics", "369.50", "369.50", "640", "360", "--image-size",
           "1280", "720", "--camera-height", "1.6"]
    tilted, levelled, level = (tmp_path / f"{n}.npz" for n in ("tilted", "levelled", "level"))
    assert data_main(["import-mot", str(EXAMPLES / "students_25fps_pitch4.mot.txt"), *cam,
                      "--out", str(tilted)]) == 0
    assert data_main(["import-mot", str(EXAMPLES / "students_25fps_pitch4.mot.txt"), *cam,
                      "--pitch", "4", "--out", str(levelled)]) == 0
    assert data_main(["import-mot", str(EXAMPLES / "students_25fps.mot.txt"), *cam,
                      "--out", str(level)]) == 0
    c = check_camera(load_sequence(tilted), bootstrap=20)
    assert abs(math.degrees(c.pitch) - 4.0) < max(3 * math.degrees(c.pitch_std), 0.3)
    np.testing.assert_allclose(load_sequence(levelled).boxes, load_sequence(level).boxes,
                               atol=0.01, equal_nan=True)
    capsys.readouterr()
    assert data_main(["check-camera", str(tilted), "--bootstrap", "10"]) == 0
    said = capsys.readouterr().out
    m = re.search(r"not level: re-import with --pitch (\d\.\d) \(data import-mot\), or "
                  r"OnlineEstimator\(pitch=", said)
    assert m, said
    # levelled half way, the advice is the whole angle again (the residual added to the 2 deg
    # applied), not the residual: re-importing with it would have gone round in circles
    half = tmp_path / "half.npz"
    assert data_main(["import-mot", str(EXAMPLES / "students_25fps_pitch4.mot.txt"), *cam,
                      "--pitch", "2", "--out", str(half)]) == 0
    capsys.readouterr()
    assert data_main(["check-camera", str(half), "--bootstrap", "10"]) == 0
    said = capsys.readouterr().out
    m2 = re.search(r"re-import with --pitch (\d\.\d) \(data import-mot; the whole angles, "
                   r"the file was levelled by --pitch 2 already\)", said)
    assert m2, said
    assert abs(float(m2.group(1)) - float(m.group(1))) <= 0.2
    short = save_sequence(load_sequence(tilted).first_frames(60), tmp_path / "short.npz")
    assert smooth_main([str(short), "--quiet", "--refine", "off",
                        "--out", str(tmp_path / "r.npz")]) == 0
    assert "short.npz: its boxes look like a camera pitched" in capsys.readouterr().err


def test_per_file_and_mixed_mountings(tmp_path, capsys, val_seqs):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    one, other = val_seqs[8], val_seqs[9]  # 662 and 631 boxes
    save_sequence(one, a)
    save_sequence(replace(other, boxes=pitch_boxes(other.boxes, other.intrinsics,
                                                   math.radians(5))), b)
    assert data_main(["check-camera", str(a), str(b), "--per-file", "--bootstrap", "5"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"{a}: pitch ") and lines[1].startswith(f"{b}: pitch +")
    assert lines[2].startswith("2 files, ")
    save_sequence(replace(other, camera_height=2.0), b)
    assert data_main(["check-camera", str(a), str(b)]) == 2
    assert "another camera or pedestrian height" in capsys.readouterr().err


def test_progress_is_told_each_bootstrap_draw(tmp_path, capsys):
    """About 0.1 s a draw, 10 s a file at the default 100: check-camera shows a bar over the
    draws (stderr, off without a terminal or with --quiet), fed by check_camera's progress."""
    seq = load_sequence(EXAMPLES / "hotel_ideal.npz")
    ticks = []
    quiet = check_camera(seq, bootstrap=4)
    told = check_camera(seq, bootstrap=4, progress=lambda: ticks.append(1))
    assert len(ticks) == 4 and told == quiet  # the same estimate
    assert data_main(["check-camera", str(EXAMPLES / "hotel_ideal.npz"), "--bootstrap", "2",
                      "--per-file", "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert out.startswith(f"{EXAMPLES / 'hotel_ideal.npz'}: pitch ") and err == ""


def _with_a_box_above_the_horizon():
    """hotel_ideal (level, exact boxes) with one box a false detection whose foot lies above
    the horizon row (cy 360): a box smooth drops as unusable."""
    seq = load_sequence(EXAMPLES / "hotel_ideal.npz")
    t, n = map(int, np.argwhere(seq.observed)[len(np.argwhere(seq.observed)) // 2])
    boxes = seq.boxes.copy()
    boxes[t, n] = [100.0, 100.0, 150.0, 300.0]
    assert boxes[t, n, 3] < seq.intrinsics[1, 2]
    return replace(seq, boxes=boxes), (t, n)


def test_one_foot_above_the_horizon_does_not_read_as_a_pitch(tmp_path, capsys, monkeypatch):
    """The box is left out of the fit (its log ratio has no value), not fitted by moving the
    horizon below its foot (9.2 deg down); smooth, reading the boxes it keeps, says nothing."""
    from types import SimpleNamespace

    import hybrid_vb.data.camera_check as camera_check
    from hybrid_vb.smooth import main as smooth_main
    from hybrid_vb.smooth_jobs import pitch_note, smooth_verdict, validate

    seq, (t, n) = _with_a_box_above_the_horizon()
    c = check_camera(seq, bootstrap=0)
    level = check_camera(load_sequence(EXAMPLES / "hotel_ideal.npz"), bootstrap=0)
    assert abs(math.degrees(c.pitch)) < 1e-3 and c.n_boxes == level.n_boxes - 1
    assert pitch_note(seq, Path("f.npz")) is None
    assert smooth_verdict(seq, "f.npz")[1] == [
        "f.npz: smooth drops 1 of 168 boxes as unusable (1 not below the horizon)"]
    src = save_sequence(seq, tmp_path / "f.npz")
    assert smooth_main([str(src), "--quiet", "--refine", "off",
                        "--out", str(tmp_path / "r.npz")]) == 0
    assert "pitched" not in capsys.readouterr().err
    # smooth's note reads the boxes it keeps, not the file's
    seen = []
    real = camera_check.check_camera

    def spy(q, **kw):
        seen.append(q.boxes)
        return real(q, **kw)

    monkeypatch.setattr(camera_check, "check_camera", spy)
    args = SimpleNamespace(odometry="on", protocol="rollout", centre_rule=False, out=None)
    assert validate(src, args, 1).pitch_note is None
    assert len(seen) == 1 and np.isnan(seen[0][t, n]).all()
