"""scripts/compare_refined.py (the README's "refined against refined"): a table on two runs of
the same files, and one-line errors (not tracebacks) for the folders a user mixes up."""

import importlib.util
import re
import shutil
from pathlib import Path

import gtsam
import numpy as np
import pytest

from hybrid_vb.smooth import main as smooth_main

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("compare_refined",
                                               ROOT / "scripts" / "compare_refined.py")
compare = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    (d / "seq").mkdir()
    src = d / "seq" / "hotel_ideal.npz"
    shutil.copy(ROOT / "examples" / "hotel_ideal.npz", src)
    assert smooth_main([str(src), "--out", str(d / "on"), "--quiet"]) == 0
    assert smooth_main([str(src), "--out", str(d / "off"), "--quiet", "--refine", "off"]) == 0
    (d / "empty").mkdir()
    return d


def test_a_table_of_two_runs(runs, capsys):
    assert compare.main([str(runs / "on"), str(runs / "off"), str(runs / "seq")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("| scene (sequences) | dx new / old |")
    assert out[-1].startswith("| pooled (1) | x")


def _mean_errors(result, seq):
    """dx and dt of one result file, straight from FORMAT.md's definitions: the ground truth
    moved into the first camera's frame with gtsam.Pose2, then mean distances over the observed
    entries (positions) and over t >= 1 (camera)."""
    first = gtsam.Pose2(*seq["gt_camera"][0])
    obs = np.isfinite(seq["boxes"][..., 0])
    dx = []
    for t, n in zip(*np.nonzero(obs)):
        p, g = result["positions"][t, n], seq["gt_positions"][t, n]
        if np.all(np.isfinite(p)) and np.all(np.isfinite(g)):
            dx.append(np.linalg.norm(p - first.transformTo(g)))
    dt = []
    for t in range(1, len(result["camera"])):
        c = first.between(gtsam.Pose2(*seq["gt_camera"][t]))
        if np.isfinite(result["camera"][t, 0]):
            dt.append(np.hypot(*(result["camera"][t, :2] - [c.x(), c.y()])))
    return np.mean(dx), np.mean(dt)


def test_the_table_numbers_against_the_result_files(runs, capsys):
    """The pooled row's ratios, recomputed from the two result files and the sequence (one
    sequence: the bootstrap interval is the point itself; no sequence to leave out)."""
    assert compare.main([str(runs / "on"), str(runs / "off"), str(runs / "seq")]) == 0
    row = capsys.readouterr().out.splitlines()[-1]
    seq = np.load(runs / "seq" / "hotel_ideal.npz", allow_pickle=False)
    new = _mean_errors(np.load(runs / "on" / "hotel_ideal.result.npz", allow_pickle=False), seq)
    old = _mean_errors(np.load(runs / "off" / "hotel_ideal.result.npz", allow_pickle=False), seq)
    ratio = [a / b for a, b in zip(new, old)]
    assert abs(ratio[0] - 1) > 0.01 and abs(ratio[1] - 1) > 0.01  # the two runs differ
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[0] == "pooled (1)"
    for cell, r in zip(cells[1:3], ratio):
        got = [float(x) for x in re.findall(r"-?\d+\.\d+", cell)]
        assert got == pytest.approx([r, r, r], abs=6e-4), cell
    below = ["1 of 1" if a < b else "0 of 1" for a, b in zip(new, old)]
    assert cells[3] == "; ".join(below) and cells[4] == "xnan; xnan"


@pytest.mark.parametrize("args, said", [
    (("on", "nope", "seq"), "error: OLD_RESULTS {d}/nope: not a folder"),
    (("on", "empty", "seq"), "error: {d}/empty/hotel_ideal.result.npz: no such file"),
    (("seq", "on", "off"), "error: SEQUENCES {d}/off: no sequence files (*.npz); the arguments "
                           "are NEW_RESULTS OLD_RESULTS SEQUENCES, in that order"),
])
def test_mixed_up_folders_are_one_line_errors(runs, capsys, args, said):
    assert compare.main([str(runs / a) for a in args]) == 2
    err = capsys.readouterr().err
    assert err == said.format(d=runs) + "\n"
