"""python -m hybrid_vb.export: CSV tracks and TUM camera files that parse back exactly."""

import csv
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb.export import CSV_HEADER, main, write_text_atomic
from hybrid_vb.geometry import wrap_angle
from hybrid_vb.sequence import Result, load_result, load_sequence, save_result, save_sequence

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def known_result(T=5, N=3, seed=0, **extras):
    """A hand-made result with known numbers; a few NaN positions and one NaN camera row."""
    rng = np.random.default_rng(seed)
    cam = rng.normal(size=(T, 3)) * [3.0, 2.0, 2.5]
    cam[0] = 0.0
    cam[3] = np.nan
    pos = rng.normal(size=(T, N, 2)) * 5.0
    pos[1, 0] = pos[4, 2] = np.nan
    A = rng.normal(size=(T, N, 2, 2))
    pcov = A @ np.swapaxes(A, -1, -2) + 0.01 * np.eye(2)
    pcov[np.isnan(pos[..., 0])] = np.nan
    B = rng.normal(size=(T, 3, 3))
    ccov = B @ np.swapaxes(B, -1, -2)
    return Result(track_ids=np.array([4, 9, 17]), camera=cam, positions=pos, camera_cov=ccov,
                  positions_cov=pcov, raw_camera=cam.copy(), raw_positions=pos.copy(),
                  protocol="rollout", extras={k: np.asarray(v) for k, v in extras.items()})


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array([r[:7] for r in rows[1:]], dtype=np.float64).reshape(-1, 7)


def yaw_of(q):
    """yaw of TUM quaternions (..., [qx, qy, qz, qw]) rotating about +z."""
    return 2 * np.arctan2(q[..., 2], q[..., 3])


def test_csv_holds_every_finite_entry_exactly(tmp_path, capsys):
    res = known_result(frame_ids=np.array([11, 12, 13, 14, 15]))
    src = save_result(res, tmp_path / "r.npz")
    out = tmp_path / "sub" / "tracks.csv"
    assert main([str(src), "--csv", str(out)]) == 0
    assert f"wrote 13 positions of 3 tracks over 5 frames to {out}" in capsys.readouterr().out
    assert out.read_text().splitlines()[0] == CSV_HEADER
    header, rows = read_csv(out)
    assert ",".join(header) == CSV_HEADER
    finite = np.isfinite(res.positions).all(-1)
    assert len(rows) == int(finite.sum()) == 13
    t, n = np.nonzero(finite)
    np.testing.assert_array_equal(rows[:, 0], res.extras["frame_ids"][t])
    np.testing.assert_array_equal(rows[:, 1], res.track_ids[n])
    np.testing.assert_allclose(rows[:, 2:4], res.positions[t, n], rtol=0, atol=1e-12)
    cov = res.positions_cov[t, n]
    np.testing.assert_allclose(rows[:, 4:], np.stack([cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]],
                                                     1), rtol=0, atol=1e-12)
    # full precision: the text parses back to the very same floats
    np.testing.assert_array_equal(rows[:, 2:4], res.positions[t, n])
    assert not [p for p in out.parent.iterdir() if p.name != "tracks.csv"]  # no temp file left


def test_csv_frame_is_t_without_frame_ids(tmp_path):
    src = save_result(known_result(), tmp_path / "r.npz")
    assert main([str(src), "--csv", str(tmp_path / "t.csv")]) == 0
    _, rows = read_csv(tmp_path / "t.csv")
    np.testing.assert_array_equal(np.unique(rows[:, 0]), np.arange(5))


def test_tum_poses_timestamps_and_height(tmp_path, capsys):
    res = known_result(timestamps=np.array([0.5, 0.9, 1.3, 1.7, 2.1]), camera_height=1.6)
    src = save_result(res, tmp_path / "r.npz")
    out = tmp_path / "cam.tum"
    assert main([str(src), "--tum", str(out)]) == 0
    assert "wrote 4 camera poses" in capsys.readouterr().out
    m = np.loadtxt(out)
    keep = np.isfinite(res.camera).all(-1)
    assert m.shape == (4, 8)
    np.testing.assert_array_equal(m[:, 0], res.extras["timestamps"][keep])
    np.testing.assert_allclose(m[:, 1:3], res.camera[keep, :2], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(m[:, 3], 1.6)
    np.testing.assert_array_equal(m[:, 4:6], 0.0)
    np.testing.assert_allclose(np.linalg.norm(m[:, 4:], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(wrap_angle(yaw_of(m[:, 4:]) - res.camera[keep, 2]), 0,
                               atol=1e-12)
    # --camera-height wins over the result's key
    assert main([str(src), "--tum", str(out), "--camera-height", "2.25"]) == 0
    np.testing.assert_array_equal(np.loadtxt(out)[:, 3], 2.25)


@pytest.mark.parametrize("extras, expected, source", [
    ({"dt": 0.1, "frame_ids": np.array([7, 8, 9, 10, 11])}, 0.1 * np.arange(7, 12),
     "frame_ids * dt"),
    ({"dt": 0.4, "frame_ids": np.array([10, 20, 30, 40, 50])}, 0.4 * np.arange(5), "t * dt"),
    ({"dt": 0.04}, 0.04 * np.arange(5), "t * dt"),
    ({"input_dt": 0.04}, 0.04 * np.arange(5), "t * dt"),
    ({}, 0.4 * np.arange(5), "t * 0.4 s"),
])
def test_tum_timestamp_rule(tmp_path, capsys, extras, expected, source):
    src = save_result(known_result(**extras), tmp_path / "r.npz")
    out = tmp_path / "c.tum"
    assert main([str(src), "--tum", str(out), "--camera-height", "1.5"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and f"timestamps: {source}" in captured.out
    keep = np.isfinite(known_result().camera).all(-1)
    np.testing.assert_allclose(np.loadtxt(out)[:, 0], expected[keep], rtol=0, atol=1e-12)


def test_tum_without_a_camera_height_notes_z_0(tmp_path, capsys):
    src = save_result(known_result(), tmp_path / "r.npz")
    assert main([str(src), "--tum", str(tmp_path / "c.tum")]) == 0
    err = capsys.readouterr().err
    assert err.startswith("note: no camera height") and "z = 0" in err
    np.testing.assert_array_equal(np.loadtxt(tmp_path / "c.tum")[:, 3], 0.0)


def test_evo_reads_the_tum_file(tmp_path):
    from evo.tools.file_interface import read_tum_trajectory_file

    res = known_result(dt=0.4, camera_height=1.6)
    src = save_result(res, tmp_path / "r.npz")
    out = tmp_path / "cam.tum"
    assert main([str(src), "--tum", str(out)]) == 0
    traj = read_tum_trajectory_file(str(out))
    keep = np.isfinite(res.camera).all(-1)
    np.testing.assert_allclose(traj.positions_xyz[:, :2], res.camera[keep, :2], atol=1e-12)
    np.testing.assert_allclose(traj.positions_xyz[:, 2], 1.6)
    np.testing.assert_allclose(traj.timestamps, 0.4 * np.flatnonzero(keep), atol=1e-12)
    wxyz = traj.orientations_quat_wxyz
    np.testing.assert_allclose(wrap_angle(2 * np.arctan2(wxyz[:, 3], wxyz[:, 0])
                                          - res.camera[keep, 2]), 0, atol=1e-12)


def test_a_real_result_exports(tmp_path):
    from hybrid_vb.smooth import main as smooth_main

    seq = load_sequence(EXAMPLES / "students_noisy.npz").without_ground_truth().first_frames(6)
    seq_path = save_sequence(seq, tmp_path / "s.npz")
    res_path = tmp_path / "r.npz"
    assert smooth_main([str(seq_path), "--quiet", "--out", str(res_path)]) == 0
    res = load_result(res_path)
    csv_path, tum = tmp_path / "t.csv", tmp_path / "c.tum"
    assert main([str(res_path), "--csv", str(csv_path), "--tum", str(tum),
                 "--sequence", str(seq_path)]) == 0
    _, rows = read_csv(csv_path)
    finite = np.isfinite(res.positions).all(-1)
    assert len(rows) == int(finite.sum()) > 0
    t, n = np.nonzero(finite)
    np.testing.assert_array_equal(rows[:, 0], seq.frame_ids[t])
    np.testing.assert_array_equal(rows[:, 1], res.track_ids[n])
    np.testing.assert_array_equal(rows[:, 2:4], res.positions[t, n])
    np.testing.assert_array_equal(rows[:, 4], res.positions_cov[t, n, 0, 0])
    m = np.loadtxt(tum)
    assert m.shape == (seq.T, 8)
    np.testing.assert_allclose(m[:, 0], seq.dt * np.arange(seq.T), atol=1e-12)  # step 10 ids
    np.testing.assert_array_equal(m[:, 1:3], res.camera[:, :2])
    np.testing.assert_array_equal(m[:, 3], seq.camera_height)
    np.testing.assert_allclose(wrap_angle(yaw_of(m[:, 4:]) - res.camera[:, 2]), 0, atol=1e-12)


def test_errors_are_one_line_exit_2(tmp_path, capsys):
    src = save_result(known_result(), tmp_path / "r.npz")
    assert main([str(src)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: nothing to write: pick --csv") and err.count("\n") == 1
    bad = tmp_path / "bad.npz"
    bad.write_text("not an npz")
    assert main([str(bad), "--csv", str(tmp_path / "t.csv")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {bad}") and err.count("\n") == 1
    assert not (tmp_path / "t.csv").exists()
    assert main([str(src), "--tum", str(tmp_path / "c.tum"), "--camera-height", "nan"]) == 2
    assert "--camera-height" in capsys.readouterr().err
    other = load_sequence(EXAMPLES / "students_noisy.npz")
    save_sequence(other, tmp_path / "s.npz")
    assert main([str(src), "--csv", str(tmp_path / "t.csv"), "--sequence",
                 str(tmp_path / "s.npz")]) == 2
    assert "do not match" in capsys.readouterr().err
    save_result(known_result(dt=-1.0), tmp_path / "neg.npz")
    assert main([str(tmp_path / "neg.npz"), "--tum", str(tmp_path / "c.tum")]) == 2
    assert "key 'dt'" in capsys.readouterr().err


def test_write_text_atomic_replaces_and_leaves_no_temp(tmp_path):
    p = tmp_path / "f.txt"
    p.write_text("old")
    write_text_atomic(p, "new\n")
    assert p.read_text() == "new\n" and [q.name for q in tmp_path.iterdir()] == ["f.txt"]


def test_csv_relative_writes_the_tracks_seen_from_the_camera(tmp_path, capsys):
    from hybrid_vb.geometry import transform_to

    res = known_result()
    rel = transform_to(res.camera[:, None, :], res.positions)
    rng = np.random.default_rng(5)
    A = rng.normal(size=rel.shape + (2,))
    rel_cov = A @ np.swapaxes(A, -1, -2) + 0.01 * np.eye(2)
    rel_cov[~np.isfinite(rel[..., 0])] = np.nan
    res.extras.update(rel_positions=rel, rel_positions_cov=rel_cov)
    src = save_result(res, tmp_path / "r.npz")
    out = tmp_path / "rel.csv"
    assert main([str(src), "--csv", str(out), "--relative"]) == 0
    assert "positions relative to the camera" in capsys.readouterr().out
    _, rows = read_csv(out)
    t, n = np.nonzero(np.isfinite(rel).all(-1))  # camera row 3 is NaN: none there
    assert len(rows) == len(t) and 3 not in rows[:, 0]
    np.testing.assert_array_equal(rows[:, 2:4], rel[t, n])
    c = rel_cov[t, n]
    np.testing.assert_array_equal(rows[:, 4:], np.stack([c[:, 0, 0], c[:, 0, 1], c[:, 1, 1]], 1))
    # a result without them (refine off, a smoothed or one-step result): one line
    src2 = save_result(known_result(), tmp_path / "r2.npz")
    assert main([str(src2), "--csv", str(tmp_path / "x.csv"), "--relative"]) == 2
    err = capsys.readouterr().err
    assert "--relative" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.csv").exists()
    assert str(src2) in err
    assert main([str(src), "--tum", str(tmp_path / "c.tum"), "--relative"]) == 2
    assert "--relative applies to --csv" in capsys.readouterr().err


def test_truth_tum_and_evo_ape_give_the_table_dt(tmp_path, capsys):
    """evo's APE of the exported estimate against the exported truth, unaligned, is the
    printed table's camera error: mean over t >= 1 of |c_est - c_gt| (FORMAT.md dt)."""
    from evo.core import metrics, sync
    from evo.tools.file_interface import read_tum_trajectory_file

    from hybrid_vb.metrics import error_terms, summarize
    from hybrid_vb.smooth import main as smooth_main

    seq = load_sequence(EXAMPLES / "eth_noisy.npz").first_frames(8)
    seq_path = save_sequence(seq, tmp_path / "s.npz")
    res_path = tmp_path / "r.npz"
    assert smooth_main([str(seq_path), "--quiet", "--out", str(res_path)]) == 0
    res = load_result(res_path)
    est, gt = tmp_path / "c.tum", tmp_path / "gt.tum"
    assert main([str(res_path), "--tum", str(est), "--truth-tum", str(gt),
                 "--sequence", str(seq_path)]) == 0
    assert "wrote 8 true camera poses" in capsys.readouterr().out
    ref, e = sync.associate_trajectories(read_tum_trajectory_file(str(gt)),
                                         read_tum_trajectory_file(str(est)))
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, e))
    dt = summarize([error_terms(seq, res.camera, res.positions, "rollout")])["dt"]
    assert ape.error[0] == pytest.approx(0.0, abs=1e-12)  # both start at the first camera
    assert ape.error[1:].mean() == pytest.approx(dt, rel=1e-9) and dt > 0.01
    truth = np.loadtxt(gt)
    np.testing.assert_allclose(truth[0, 1:], [0, 0, seq.camera_height, 0, 0, 0, 1], atol=1e-12)
    np.testing.assert_array_equal(truth[:, 0], np.loadtxt(est)[:, 0])
    # one line each: no sequence, a sequence without ground truth
    assert main([str(res_path), "--truth-tum", str(gt)]) == 2
    assert "--truth-tum needs --sequence" in capsys.readouterr().err
    bare = save_sequence(seq.without_ground_truth(), tmp_path / "bare.npz")
    assert main([str(res_path), "--truth-tum", str(gt), "--sequence", str(bare)]) == 2
    assert capsys.readouterr().err.strip().endswith("has no ground truth (no 'gt_camera' key)")


def test_csv_source_says_what_each_row_rests_on(tmp_path, capsys):
    """A 25 fps import: rows between the 0.4 s keyframes are 'interpolated', keyframe rows
    'box' where the input has a box there and 'predicted' where not; a track whose only box
    falls between keyframes gets no row and smooth says so."""
    from hybrid_vb.data.cli import main as data_main
    from hybrid_vb.sequence import load_result
    from hybrid_vb.smooth import main as smooth_main

    mot = Path(__file__).resolve().parents[1] / "examples" / "students_25fps.mot.txt"
    rows = mot.read_text().splitlines() + ["12,7777,600,300,30,90,1,-1,-1,-1"]  # not a keyframe
    (tmp_path / "t.txt").write_text("\n".join(rows) + "\n")
    seq_path, res_path, out = tmp_path / "s.npz", tmp_path / "s.result.npz", tmp_path / "t.csv"
    assert data_main(["import-mot", str(tmp_path / "t.txt"), "--fps", "25", "--intrinsics",
                      "369.50", "369.50", "640", "360", "--image-size", "1280", "720",
                      "--camera-height", "1.6", "--out", str(seq_path)]) == 0
    capsys.readouterr()
    assert smooth_main([str(seq_path), "--out", str(res_path)]) == 0
    assert ("1 track with boxes only between keyframes gets no estimate"
            in capsys.readouterr().err)
    assert main([str(res_path), "--csv", str(out)]) == 0
    res, seq = load_result(res_path), load_sequence(seq_path)
    with open(out, newline="") as fh:
        table = list(csv.reader(fh))[1:]
    key = res.extras["keyframe"]
    col = {int(i): n for n, i in enumerate(res.track_ids)}
    frame = {int(f): t for t, f in enumerate(res.extras["frame_ids"])}
    got = {}
    for r in table:
        t, n = frame[int(r[0])], col[int(r[1])]
        want = ("interpolated" if not key[t] else
                "box" if np.isfinite(seq.boxes[t, n]).all() else "predicted")
        assert r[7] == want, (r, want)
        got[want] = got.get(want, 0) + 1
    assert set(got) == {"box", "predicted", "interpolated"}, got
    assert 7777 not in {int(r[1]) for r in table}


def test_nothing_is_written_before_every_output_is_checked_and_made(tmp_path, capsys):
    """A later output that cannot be written, or a result whose timestamps cannot be, left the
    CSV written before the error; now no file is written at all."""
    src = save_result(known_result(), tmp_path / "r.npz")
    csv_path = tmp_path / "out" / "ok.csv"
    assert main([str(src), "--csv", str(csv_path), "--tum", "/proc/x.tum"]) == 2
    err = capsys.readouterr().err
    assert err == ("error: --tum /proc/x.tum: cannot write to the folder /proc (the folder "
                   "exists but takes no new files)\n")
    assert not csv_path.exists()
    stamps = np.arange(5.0)
    stamps[3] = np.nan
    bad = save_result(known_result(timestamps=stamps), tmp_path / "nan.npz")
    assert main([str(bad), "--csv", str(csv_path), "--tum", str(tmp_path / "out" / "c.tum")]) == 2
    assert "key 'timestamps': non-finite value nan at frame 3" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_folder_as_an_output_is_named_as_such(tmp_path, capsys):
    src = save_result(known_result(), tmp_path / "r.npz")
    (tmp_path / "d").mkdir()
    for flag, kind in (("--csv", "TRACKS.csv"), ("--tum", "CAMERA.tum")):
        assert main([str(src), flag, str(tmp_path / "d")]) == 2
        assert capsys.readouterr().err == (f"error: {flag} {tmp_path / 'd'}: is a folder; give a "
                                           f"file name ({kind})\n")


def test_dash_writes_to_stdout(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    src = save_result(known_result(), tmp_path / "r.npz")
    assert main([str(src), "--csv", "-", "--tum", "c.tum"]) == 0
    out, err = capsys.readouterr()
    assert out.splitlines()[0] == CSV_HEADER and len(out.splitlines()) == 14
    assert "wrote 13 positions of 3 tracks over 5 frames to stdout" in err
    assert "wrote 4 camera poses to c.tum" in err  # stdout holds the CSV alone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.tum", "r.npz"]  # no file "-"
    assert main([str(src), "--csv", "-", "--tum", "-"]) == 2
    assert capsys.readouterr().err == ("error: --csv and --tum: only one output can go to "
                                       "stdout ('-')\n")
