"""scripts/compare_refined.py (the README's "refined against refined"): a table on two runs of
the same files, and one-line errors (not tracebacks) for the folders a user mixes up."""

import importlib.util
import shutil
from pathlib import Path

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
