"""A result knows the inputs it was made from (``input_digest``): ``smooth --skip-existing``
never reuses a result of other boxes, ``score`` and ``export --sequence`` refuse one, and the
two file kinds given the wrong way round are named as such."""

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb.errors import FormatError
from hybrid_vb.export import main as export_main
from hybrid_vb.input_digest import input_digest, made_from
from hybrid_vb.score import main as score_main
from hybrid_vb.sequence import load_result, load_sequence, save_sequence
from hybrid_vb.smooth import main as smooth_main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A short Students walk, its result, and a copy of the walk with other boxes (same
    name, T and track ids: what ``--skip-existing`` used to take for the same file)."""
    d = tmp_path_factory.mktemp("digest")
    seq = load_sequence(EXAMPLES / "students_wheel.npz").first_frames(6)
    a, b = d / "a", d / "b"
    a.mkdir()
    b.mkdir()
    save_sequence(seq, a / "walk.npz")
    save_sequence(replace(seq, boxes=seq.boxes + 0.5), b / "walk.npz")
    out = d / "res"
    assert smooth_main([str(a), "--out", str(out), "--quiet"]) == 0
    return d, seq, out / "walk.result.npz"


def test_the_digest_covers_what_the_estimate_reads_and_nothing_else(made):
    _, seq, rp = made
    res = load_result(rp)
    assert str(res.extras["input_digest"]) == input_digest(seq)
    assert made_from(res, seq) is True
    # the ground truth is not read: another truth, the same digest
    assert input_digest(replace(seq, gt_camera=seq.gt_camera + 1)) == input_digest(seq)
    for other in (replace(seq, boxes=seq.boxes + 1e-9), replace(seq, camera_height=1.5),
                  replace(seq, odometry=None, odometry_sigma=None),
                  replace(seq, extras={**seq.extras,
                                       "bottom_cut": np.zeros(seq.boxes.shape[:2], bool)})):
        assert input_digest(other) != input_digest(seq)
    # a result of the file run with --odometry off is still made from that file
    bare = replace(seq, odometry=None, odometry_sigma=None)
    res.extras["input_digest"] = np.array(input_digest(bare))
    assert made_from(res, seq) is True
    del res.extras["input_digest"]
    assert made_from(res, seq) is None  # written before the key: not known


def test_skip_existing_redoes_a_result_of_other_boxes(made, tmp_path, capsys):
    d, _, made_rp = made
    rp = tmp_path / "walk.result.npz"
    shutil.copy(made_rp, rp)
    before = load_result(rp)
    assert smooth_main([str(d / "b"), "--out", str(tmp_path), "--skip-existing"]) == 0
    assert f"wrote {rp}" in capsys.readouterr().out
    after = load_result(rp)
    assert made_from(after, load_sequence(d / "b" / "walk.npz"))
    assert not np.array_equal(after.camera, before.camera)
    # and the same inputs again are skipped; with --odometry off they are not the same
    assert smooth_main([str(d / "b"), "--out", str(tmp_path), "--skip-existing"]) == 0
    assert "skipped 1 input whose result is" in capsys.readouterr().err
    assert smooth_main([str(d / "b"), "--out", str(tmp_path), "--skip-existing",
                        "--odometry", "off"]) == 0
    assert f"wrote {rp}" in capsys.readouterr().out


def test_score_and_export_refuse_a_result_of_other_inputs(made, capsys):
    d, _, rp = made
    other = d / "b" / "walk.npz"
    assert score_main([str(other), str(rp)]) == 2
    err = capsys.readouterr().err
    assert f"{rp}: was not made from {other}" in err and err.count("\n") == 1
    assert export_main([str(rp), "--sequence", str(other), "--csv", str(d / "x.csv")]) == 2
    assert "was not made from --sequence" in capsys.readouterr().err
    assert not (d / "x.csv").exists()
    assert score_main([str(d / "a" / "walk.npz"), str(rp)]) == 0  # its own file scores


def test_a_result_given_as_a_sequence_and_back_is_named(made, capsys):
    d, _, rp = made
    with pytest.raises(FormatError, match="this is a result file .* not a sequence"):
        load_sequence(rp)
    assert smooth_main([str(rp)]) == 2
    assert "this is a result file" in capsys.readouterr().err
    assert export_main([str(d / "a" / "walk.npz"), "--csv", str(d / "y.csv")]) == 2
    assert "this is a sequence file, not a result" in capsys.readouterr().err


def test_a_folder_of_result_files_only_is_refused(made, capsys):
    _, _, rp = made
    assert smooth_main([str(rp.parent)]) == 2
    err = capsys.readouterr().err
    assert "folder holds only result files (1 *.result.npz), no sequence" in err


def test_score_names_the_sequences_without_a_result(made, tmp_path, capsys):
    d, seq, rp = made
    folder = tmp_path / "seqs"
    folder.mkdir()
    save_sequence(seq, folder / "walk.npz")
    save_sequence(seq, folder / "lonely.npz")
    assert score_main([str(folder), str(rp.parent)]) == 0
    assert "(1 without a result: lonely.npz)" in capsys.readouterr().out
