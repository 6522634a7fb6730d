"""python -m hybrid_vb.smooth on the shipped examples: results, tables, errors."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb.npzio import read_npz
from hybrid_vb.sequence import load_result, load_sequence, save_sequence
from hybrid_vb.smooth import main as smooth_main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
HOTEL = EXAMPLES / "hotel_ideal.npz"


def short_copy(src, dst, T=8, strip_gt=False):
    seq = load_sequence(src).first_frames(T)
    if strip_gt:
        seq = seq.without_ground_truth()
    return save_sequence(seq, dst)


def test_main_job_on_an_example_prints_the_table(tmp_path, capsys):
    src = short_copy(HOTEL, tmp_path / "hotel.npz")
    out = tmp_path / "r.npz"
    assert smooth_main([str(src), "--out", str(out), "--plot", str(tmp_path / "p.png")]) == 0
    text = capsys.readouterr().out
    assert "refine-off" in text and "refine-on" in text and "in95" in text
    assert "fell back" in text
    res = load_result(out)
    seq = load_sequence(src)
    assert res.protocol == "rollout" and res.camera.shape == (seq.T, 3)
    np.testing.assert_allclose(res.camera[0], 0, atol=1e-6)
    for cam in (res.camera, res.raw_camera, res.extras["online_camera"]):  # the origin, exactly
        assert (cam[0] == 0).all() and not np.signbit(cam[0]).any()
    assert np.isfinite(res.positions[seq.observed]).all()
    assert np.isfinite(res.positions_cov[seq.observed]).all()
    assert "raw_camera_cov" in res.extras and res.extras["refine_failed"].shape == (seq.T,)
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_smoothed_estimate_under_the_main_keys(tmp_path, capsys):
    src = short_copy(EXAMPLES / "students_noisy.npz", tmp_path / "s.npz", T=14)
    on, sm = tmp_path / "on.npz", tmp_path / "sm.npz"
    assert smooth_main([str(src), "--out", str(on), "--window", "4", "--quiet",
                        "--estimate", "online"]) == 0
    assert smooth_main([str(src), "--out", str(sm), "--window", "4", "--estimate",
                        "smoothed"]) == 0
    assert "fixed-lag smoothed" in capsys.readouterr().out
    a, b = load_result(on), load_result(sm)
    assert str(a.extras["estimate_kind"]) == "online"
    assert str(b.extras["estimate_kind"]) == "smoothed"
    # the same run, the two kinds swapped between the main keys and the extra ones
    np.testing.assert_array_equal(b.camera, a.extras["smoothed_camera"])
    np.testing.assert_array_equal(b.positions, a.extras["smoothed_positions"])
    np.testing.assert_array_equal(b.extras["online_camera"], a.camera)
    np.testing.assert_allclose(b.extras["online_positions_cov"], a.positions_cov)
    obs = load_sequence(src).observed
    assert np.isfinite(b.positions_cov[obs]).all() and np.isfinite(b.camera_cov).all()
    assert not np.array_equal(b.camera, a.camera)
    for bad in (["--refine", "off"], ["--protocol", "one-step"]):
        rc = smooth_main([str(src), "--out", str(tmp_path / "x.npz"), "--estimate", "smoothed",
                          *bad])
        err = capsys.readouterr().err
        assert rc == 2 and "--estimate smoothed needs" in err and "Traceback" not in err


def test_the_default_estimate_is_the_batch_where_the_graph_runs(tmp_path, capsys):
    """A file is offline: with the smoother and the rollout the default is the batch (the
    online estimate beside it under online_*); without them, the online estimate."""
    src = short_copy(HOTEL, tmp_path / "h.npz")
    cases = (([], "batch"), (["--refine", "off"], "online"),
             (["--protocol", "one-step"], "online"))
    for extra, kind in cases:
        out = tmp_path / f"r_{kind}_{len(extra)}.npz"
        assert smooth_main([str(src), "--out", str(out), *extra]) == 0
        printed = capsys.readouterr().out
        res = load_result(out)
        assert str(res.extras["estimate_kind"]) == kind
        assert ("refine-on: the batch estimate" in printed) == (kind == "batch")
        flat = " ".join(printed.split())  # the table's legend, wrapped, names its protocol
        assert "columns (m, rad): dx, the pedestrians' mean world position error;" in flat
        assert ("one-step: each frame from the true previous state" in flat) == (
            "one-step" in extra)
    res = load_result(tmp_path / "r_batch_0.npz")
    assert "online_camera" in res.extras and not np.array_equal(res.camera,
                                                                res.extras["online_camera"])


def test_without_ground_truth_prints_no_accuracy(tmp_path, capsys):
    src = short_copy(HOTEL, tmp_path / "bare.npz", strip_gt=True)
    assert "gt_camera" not in read_npz(src)
    assert smooth_main([str(src), "--out", str(tmp_path / "r.npz")]) == 0
    text = capsys.readouterr().out
    assert "no ground truth" in text and "refine-on |" not in text
    assert load_result(tmp_path / "r.npz").T == 8
    rc = smooth_main([str(src), "--protocol", "one-step", "--out", str(tmp_path / "x.npz")])
    err = capsys.readouterr().err
    assert rc == 2 and "needs ground truth" in err and "Traceback" not in err


def test_one_step_refine_off_and_folder_input(tmp_path, capsys):
    d = tmp_path / "in"
    short_copy(HOTEL, d / "a.npz")
    short_copy(EXAMPLES / "students_noisy.npz", d / "b.npz")
    assert smooth_main([str(d), "--protocol", "one-step", "--refine", "off", "--out",
                        str(tmp_path / "res")]) == 0
    out = capsys.readouterr()
    text = out.out
    assert "pooled" in text and "refine-on |" not in text
    # stderr is no terminal here (tqdm is off): one line per sequence as its result comes back
    assert "[1/2] a.npz" in out.err and "[2/2] b.npz" in out.err
    for name in ("a", "b"):
        r = load_result(tmp_path / "res" / f"{name}.result.npz")
        assert r.protocol == "one-step"
        np.testing.assert_array_equal(r.camera, r.raw_camera)


def _arrays():
    return read_npz(HOTEL)


def _bad_files(tmp_path):
    cases = {}
    a = _arrays()
    del a["boxes"]
    cases["missing"] = (a, "'boxes'")
    a = _arrays()
    a["intrinsics"] = a["intrinsics"].copy()
    a["intrinsics"][0, 0] = np.nan
    cases["nan_K"] = (a, "'intrinsics'")
    a = _arrays()
    b = a["boxes"].copy()
    t, n = np.argwhere(np.isfinite(b[..., 0]))[0]
    b[t, n, 2] = b[t, n, 0] - 5
    a["boxes"] = b
    cases["inverted"] = (a, f"frame {t}")
    a = _arrays()
    a["gt_camera"] = a["gt_camera"][:, :2]
    cases["shape"] = (a, "'gt_camera'")
    a = _arrays()
    a["boxes"] = np.array([{"x": 1}], dtype=object)
    cases["pickle"] = (a, "pickled")
    a = _arrays()
    a["boxes"], a["gt_camera"], a["gt_positions"] = (a["boxes"][:1], a["gt_camera"][:1],
                                                    a["gt_positions"][:1])
    cases["one_frame"] = (a, "T >= 2")
    out = {}
    for name, (arrays, needle) in cases.items():
        p = tmp_path / f"{name}.npz"
        np.savez(p, **arrays)
        out[name] = (p, needle)
    junk = tmp_path / "junk.npz"
    junk.write_text("not an npz")
    out["not_npz"] = (junk, "not a .npz")
    return out


def test_malformed_inputs_give_one_line_errors(tmp_path, capsys):
    for name, (path, needle) in _bad_files(tmp_path).items():
        rc = smooth_main([str(path), "--out", str(tmp_path / "o.npz"), "--quiet"])
        err = capsys.readouterr().err.strip()
        assert rc == 2, name
        assert len(err.splitlines()) == 1 and needle in err and "Traceback" not in err, (name,
                                                                                       err)
    assert not (tmp_path / "o.npz").exists()


def test_module_entry_point_help_and_bad_checkpoint(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hybrid_vb.smooth", "--help"], capture_output=True,
                       text=True)
    assert r.returncode == 0 and "--refine" in r.stdout and "--protocol" in r.stdout
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"nope")
    r = subprocess.run([sys.executable, "-m", "hybrid_vb.smooth", str(HOTEL), "--checkpoint",
                        str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "checkpoint" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("window", ["1"])
def test_bad_window(tmp_path, capsys, window):
    rc = smooth_main([str(HOTEL), "--window", window, "--out", str(tmp_path / "o.npz")])
    assert rc == 2 and "--window" in capsys.readouterr().err


def test_score_reads_only_the_written_files(tmp_path, capsys):
    from hybrid_vb.score import main as score_main
    from hybrid_vb.score import score

    d = tmp_path / "seq"
    short_copy(HOTEL, d / "a.npz")
    short_copy(EXAMPLES / "eth_noisy.npz", d / "b.npz")
    assert smooth_main([str(d), "--out", str(tmp_path / "res"), "--quiet",
                        "--json", str(tmp_path / "t.json")]) == 0
    out = score(d, tmp_path / "res")
    import json
    table = json.loads((tmp_path / "t.json").read_text())
    for k in ("dx", "dt", "in95"):
        assert out["refined"][k] == pytest.approx(table["refine-on"][k])
        assert out["network alone (raw_*)"][k] == pytest.approx(table["refine-off"][k])
    assert score_main([str(d), str(tmp_path / "res")]) == 0
    printed = capsys.readouterr().out
    assert "refined" in printed and "per sequence: dx median" in printed
    q = out["ratio_refined_over_raw"]["dt"]["per_sequence"]
    assert q["n"] == 2 and 0 <= q["a_below"] <= 2
    assert score_main([str(d), str(tmp_path / "nothing")]) == 2
    # --baseline: another run's network alone (here a refine-off run of the same model)
    assert smooth_main([str(d), "--out", str(tmp_path / "off"), "--quiet", "--refine",
                        "off"]) == 0
    both = score(d, tmp_path / "res", tmp_path / "off")
    base = both["baseline network alone (its raw_*)"]
    for k in ("dx", "dt"):
        assert base[k] == pytest.approx(table["refine-off"][k])
        r = both["ratio_refined_over_baseline"][k]
        assert r["ratio"] == pytest.approx(table["refine-on"][k] / table["refine-off"][k],
                                           rel=1e-9)
        assert r["low"] <= r["ratio"] <= r["high"]
    (tmp_path / "off" / "b.result.npz").unlink()
    assert score_main([str(d), str(tmp_path / "res"), "--baseline", str(tmp_path / "off")]) == 2
    assert "--baseline" in capsys.readouterr().err
    # --common: the sequences both runs have, every row on them (here a alone)
    one = score(d, tmp_path / "res", tmp_path / "off", common=True)
    assert one["without_baseline"] == 1 and one["refined"]["n_sequences"] == 1
    (d / "b.npz").rename(tmp_path / "b.npz")
    alone = score(d, tmp_path / "res")
    for k in ("dx", "dt", "in95"):
        assert one["refined"][k] == pytest.approx(alone["refined"][k], rel=1e-12)
    (tmp_path / "b.npz").rename(d / "b.npz")
    assert score_main([str(d), str(tmp_path / "res"), "--baseline", str(tmp_path / "off"),
                       "--common"]) == 0
    assert "1 left out without a baseline result" in capsys.readouterr().out
    assert score_main([str(d), str(tmp_path / "res"), "--common"]) == 2
    assert "--common needs --baseline" in capsys.readouterr().err
    # one file and its result, as `smooth FILE` writes it; results beside the sequences skipped
    single = score(d / "a.npz", tmp_path / "res" / "a.result.npz")
    (d / "b.npz").rename(tmp_path / "b.npz")
    for k in ("dx", "dt", "in95"):
        assert single["refined"][k] == pytest.approx(one["refined"][k], rel=1e-12)
    (tmp_path / "b.npz").rename(d / "b.npz")
    (tmp_path / "res" / "a.result.npz").rename(d / "a.result.npz")
    assert score(d, d)["refined"]["n_sequences"] == 1  # a.result.npz is no sequence
    assert score_main([str(d / "a.npz"), str(d / "a.result.npz")]) == 0
    printed = capsys.readouterr().out
    assert "1 sequence (0 without" in printed and "per sequence" not in printed
    assert score_main([str(d), str(d / "a.result.npz")]) == 2
    assert "a single result file scores a single sequence file" in capsys.readouterr().err
    assert score_main([str(tmp_path / "absent"), str(d)]) == 2
    assert capsys.readouterr().err.strip().endswith("absent: no such file or folder")


@pytest.mark.parametrize("protocol,refine,estimate", [
    ("one-step", "on", "online"), ("one-step", "off", "online"), ("rollout", "on", "online"),
    ("rollout", "off", "online"), ("rollout", "on", "smoothed")])
def test_a_sequence_where_nobody_is_ever_seen(tmp_path, capsys, protocol, refine, estimate):
    seq = load_sequence(short_copy(HOTEL, tmp_path / "full.npz"))
    seq.boxes = seq.boxes[:, :0]
    seq.gt_positions = seq.gt_positions[:, :0]
    seq.track_ids = seq.track_ids[:0]
    src = save_sequence(seq, tmp_path / "empty.npz")
    out = tmp_path / "r.npz"
    rc = smooth_main([str(src), "--protocol", protocol, "--refine", refine, "--estimate",
                      estimate, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    res = load_result(out)
    assert res.positions.shape == (seq.T, 0, 2) and np.isfinite(res.camera).all()
    assert "empty.npz: not one pedestrian box in any frame" in err


def test_an_unwritable_output_is_refused_before_the_work(tmp_path, capsys):
    src = short_copy(HOTEL, tmp_path / "hotel.npz")
    blocker = tmp_path / "file"  # a file where a folder is needed: no folder can be made there
    blocker.write_text("x")
    for flag, value in (("--out", blocker / "r.npz"), ("--out", blocker / "res"),
                        ("--plot", blocker / "p.png"), ("--json", blocker / "t.json")):
        rc = smooth_main([str(src), flag, str(value), "--quiet"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and err.count("\n") == 0, err
        assert err.startswith(f"error: {flag} {value}: {blocker} is a file, not a folder"), err
        assert "Traceback" not in err
    assert not list(tmp_path.glob("*.result.npz"))  # nothing was run
    assert not any(p.name.endswith(".tmp") for p in tmp_path.rglob("*"))
    # a folder where the plot, the animation or the table goes: said before the work too
    for flag, name in (("--plot", "p.png"), ("--animate", "a.gif"), ("--json", "t.json")):
        (tmp_path / name).mkdir()
        rc = smooth_main([str(src), flag, str(tmp_path / name), "--quiet"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and err == f"error: {flag} {tmp_path / name}: is a folder; give a file " \
            f"name (FILE.{name.split('.')[1]})", err
    assert not list(tmp_path.glob("*.result.npz"))


def test_a_plot_not_named_png_is_refused_before_the_work(tmp_path, capsys):
    src = short_copy(HOTEL, tmp_path / "hotel.npz")
    for name in ("p.pdf", "p.jpg", "p"):
        plot = tmp_path / name
        rc = smooth_main([str(src), "--out", str(tmp_path / "r.npz"), "--plot", str(plot),
                          "--quiet"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and err == (f"error: --plot {plot}: a plot is written as a PNG; give a "
                                   "name ending in .png"), err
        assert not plot.exists() and not (tmp_path / "r.npz").exists()  # nothing was run


def test_each_protocol_runs_its_own_shipped_model(tmp_path):
    """The rollout runs the model trained on its own rollouts, the one-step protocol the
    teacher-forced one; each result names the checkpoint that wrote it."""
    from hybrid_vb.estimator import DEFAULT_CHECKPOINT, ONE_STEP_CHECKPOINT, checkpoint_id

    assert DEFAULT_CHECKPOINT != ONE_STEP_CHECKPOINT
    src = short_copy(HOTEL, tmp_path / "h.npz")
    for protocol, ck in (("rollout", DEFAULT_CHECKPOINT), ("one-step", ONE_STEP_CHECKPOINT)):
        out = tmp_path / f"{protocol}.npz"
        assert smooth_main([str(src), "--protocol", protocol, "--out", str(out),
                            "--quiet"]) == 0
        assert str(load_result(out).extras["checkpoint"]) == checkpoint_id(ck)


def test_the_frame_bar_says_when_the_batch_solve_runs():
    import io

    from tqdm import tqdm

    from hybrid_vb.smooth import _frame_progress

    for batch in (True, False):
        buf = io.StringIO()
        bar = tqdm(total=3, file=buf, disable=False, mininterval=0)
        progress = _frame_progress(bar, 3, batch)
        for t in (1, 2):
            progress(t)
        assert "solving" not in buf.getvalue()
        progress(3)
        bar.close()
        assert bar.n == 3 and ("solving the whole sequence" in buf.getvalue()) == batch


def test_score_says_what_made_the_results_and_warns_when_they_differ(tmp_path, capsys):
    """score names the kind of result it pools (refine, estimate, model); refine-off results
    get a note (their 'refined' row is the network again), a mixed folder a warning."""
    from hybrid_vb.score import main as score_main

    d = tmp_path / "seq"
    short_copy(HOTEL, d / "a.npz")
    short_copy(EXAMPLES / "eth_noisy.npz", d / "b.npz")
    assert smooth_main([str(d), "--out", str(tmp_path / "off"), "--refine", "off",
                        "--quiet"]) == 0
    assert smooth_main([str(d / "a.npz"), "--out", str(tmp_path / "on" / "a.result.npz"),
                        "--estimate", "online", "--quiet"]) == 0
    capsys.readouterr()
    assert score_main([str(d), str(tmp_path / "off")]) == 0
    got = capsys.readouterr()
    assert "results: refine off (the network alone), vb_r_all_noisy.pt:" in got.out
    assert "note: refine-off results" in got.err and "warning" not in got.err
    (tmp_path / "off" / "a.result.npz").replace(tmp_path / "a_off.npz")
    (tmp_path / "on" / "a.result.npz").replace(tmp_path / "off" / "a.result.npz")
    assert score_main([str(d), str(tmp_path / "off")]) == 0
    err = capsys.readouterr().err
    assert "warning: the results were made differently and are pooled" in err
    assert "refine on, online estimate, vb_r_all_noisy.pt:" in err


def test_a_row_over_fewer_files_says_so(tmp_path, capsys):
    # odometry rows hold only the files with readings: pooled beside rows over all the files,
    # unlabelled, they read as if the hybrid were three times worse than dead reckoning
    files = [str(EXAMPLES / "students_noisy.npz"), str(EXAMPLES / "students_wheel.npz")]
    out_dir = tmp_path / "r"
    assert smooth_main(files + ["--estimate", "online", "--out", str(out_dir)]) == 0
    out = capsys.readouterr().out
    assert "| odometry alone (1 of 2 sequences) |" in out
    assert "| refine-on, no odometry (1 of 2 sequences) |" in out
    assert "| refine-on |" in out and "a row over fewer sequences holds only the files" in out
    assert "ms / frame: the" not in out
    # one result reused: the timing is the other file's alone, and the table says so
    (out_dir / "students_wheel.result.npz").unlink()
    assert smooth_main(files + ["--estimate", "online", "--out", str(out_dir),
                                "--skip-existing"]) == 0
    out = capsys.readouterr().out
    assert ("ms / frame: the 1 sequence run now (the others' results were reused: "
            "--skip-existing)") in out
