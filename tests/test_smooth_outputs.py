"""What smooth writes besides the results, and where: the plot and animation of the first
input, an --out folder whatever its name, no folder left behind by a run that wrote nothing,
the table's legend."""

import time
from pathlib import Path

from hybrid_vb import smooth
from hybrid_vb.sequence import load_sequence, save_sequence
from hybrid_vb.smooth import main as smooth_main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
HOTEL = EXAMPLES / "hotel_ideal.npz"
_run_task = smooth._run_task


def short_copy(src, dst, T=8):
    return save_sequence(load_sequence(src).first_frames(T), dst)


def test_a_rerun_that_skips_every_input_still_draws_the_plot(tmp_path, capsys):
    src = short_copy(HOTEL, tmp_path / "h.npz")
    base = [str(src), "--out", str(tmp_path / "h.result.npz"), "--quiet"]
    assert smooth_main(base) == 0
    plot, gif = tmp_path / "p.png", tmp_path / "a.gif"
    assert smooth_main(base + ["--skip-existing", "--plot", str(plot), "--animate",
                               str(gif)]) == 0
    assert capsys.readouterr().err == ""
    assert plot.stat().st_size > 10_000 and gif.read_bytes()[:6] == b"GIF89a"


def _long_one_last(est, task):
    """smooth's task, the first input held back so that the second one's result comes first."""
    if "a_long" in task[0][1]:
        time.sleep(3)
    return _run_task(est, task)


def test_with_jobs_the_plot_is_of_the_first_input_not_the_first_result_back(tmp_path,
                                                                             monkeypatch):
    import hybrid_vb.plots

    d = tmp_path / "seqs"
    short_copy(HOTEL, d / "a_long.npz", T=12)
    short_copy(EXAMPLES / "eth_noisy.npz", d / "b_short.npz", T=6)
    drawn = []
    monkeypatch.setattr(hybrid_vb.plots, "plot_result",
                        lambda seq, res, path, name=None: drawn.append((name, seq.T, res.T)))
    monkeypatch.setattr(smooth, "_run_task", _long_one_last)
    assert smooth_main([str(d), "--out", str(tmp_path / "r"), "--jobs", "2", "--quiet",
                        "--plot", str(tmp_path / "p.png")]) == 0
    assert drawn == [("a_long", 12, 12)]


def test_a_plot_with_no_result_to_draw_says_so(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not an npz")
    rc = smooth_main([str(bad), "--out", str(tmp_path / "r.npz"), "--plot",
                      str(tmp_path / "p.png"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and f"--plot {tmp_path / 'p.png'}: not written, no sequence has a result" in err
    assert not (tmp_path / "p.png").exists()



def test_an_existing_folder_named_npz_is_an_output_folder(tmp_path, capsys):
    src = short_copy(HOTEL, tmp_path / "h.npz")
    other = short_copy(EXAMPLES / "eth_noisy.npz", tmp_path / "e.npz", T=6)
    folder = tmp_path / "resdir.npz"
    folder.mkdir()
    assert smooth_main([str(src), "--out", str(folder), "--quiet", "--refine", "off"]) == 0
    assert smooth_main([str(src), str(other), "--out", str(folder), "--quiet",
                        "--refine", "off"]) == 0
    assert sorted(p.name for p in folder.iterdir()) == ["e.result.npz", "h.result.npz"]
    # a folder where a result file goes: one line before the work, not "Is a directory" after
    (folder / "h.result.npz").unlink()
    (folder / "h.result.npz").mkdir()
    rc = smooth_main([str(src), "--out", str(folder), "--refine", "off"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err == (f"error: {src}: its result {folder / 'h.result.npz'} is a "
                               "folder; move it away or give another --out")


def _fails(est, task):
    from hybrid_vb.estimator import EstimationError

    raise EstimationError(f"{task[0][1]}: the estimate diverged (made to, in this test)")


def test_a_run_that_writes_nothing_leaves_no_folder_behind(tmp_path, capsys, monkeypatch):
    src = short_copy(HOTEL, tmp_path / "h.npz")
    monkeypatch.setattr(smooth, "_run_task", _fails)
    rc = smooth_main([str(src), "--out", str(tmp_path / "new" / "res"), "--plot",
                      str(tmp_path / "plots" / "p.png"), "--quiet"])
    assert rc == 2 and "the estimate diverged (made to" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.npz"]
    # refused after a first folder was made (the second cannot be): none left either
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = smooth_main([str(src), "--out", str(tmp_path / "new" / "res"), "--json",
                      str(blocker / "t.json"), "--quiet"])
    assert rc == 2 and f"error: --json {blocker / 't.json'}" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "h.npz"]
    # a folder that was there is kept, empty or not
    (tmp_path / "kept").mkdir()
    assert smooth_main([str(src), "--out", str(tmp_path / "kept"), "--quiet"]) == 2
    assert (tmp_path / "kept").is_dir()


def test_the_legend_says_what_ms_per_frame_counts(tmp_path, capsys):
    """ms / frame is per estimated 0.4 s frame (the keyframes: a 25 fps file's per input frame
    is ten times less), and the legend under the table says so."""
    from hybrid_vb.smooth_report import Tally

    src = short_copy(HOTEL, tmp_path / "h.npz")
    assert smooth_main([str(src), "--out", str(tmp_path / "r.npz"), "--refine", "off"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert ("ms / frame, the time per estimated 0.4 s frame (a keyframe: of a 25 fps file, one "
            "frame in 10)") in out
    # what the column divides by: the keyframes a result was estimated on
    from hybrid_vb.sequence import load_result

    res = load_result(tmp_path / "r.npz")
    tally = Tally("rollout", refine=False)
    tally.add_terms(load_sequence(src), res)
    tally.add_run(res, n_key=4, t_raw=0.2, t_ref=0.0)
    assert tally.rows()["refine-off"]["ms_per_frame"] == 50.0
