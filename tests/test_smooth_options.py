"""smooth's options that only go together: which the result records, which ``--skip-existing``
compares, and which are refused (one line, before any work) where they would do nothing."""

from pathlib import Path

import numpy as np

from hybrid_vb.npzio import read_npz, write_npz
from hybrid_vb.sequence import load_result, load_sequence, save_sequence
from hybrid_vb.smooth import main as smooth_main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
HOTEL = EXAMPLES / "hotel_ideal.npz"


def short_copy(src, dst, T=8):
    return save_sequence(load_sequence(src).first_frames(T), dst)


def test_skip_existing_redoes_a_result_of_another_window(tmp_path, capsys):
    src = short_copy(HOTEL, tmp_path / "h.npz")
    out = tmp_path / "h.result.npz"
    base = [str(src), "--out", str(out)]
    assert smooth_main(base) == 0
    assert int(load_result(out).extras["window"]) == 10  # the shipped model's calibration
    capsys.readouterr()
    assert smooth_main(base + ["--window", "3", "--skip-existing"]) == 0
    got = capsys.readouterr()
    assert f"wrote {out}" in got.out and "skipped" not in got.err
    assert int(load_result(out).extras["window"]) == 3
    # the same window again is skipped; the default one is not the same
    assert smooth_main(base + ["--window", "3", "--skip-existing"]) == 0
    assert "skipped 1 input" in capsys.readouterr().err
    assert smooth_main(base + ["--skip-existing"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    assert int(load_result(out).extras["window"]) == 10
    # a result written before the key is made again
    arrays = read_npz(out)
    del arrays["window"]
    write_npz(out, arrays)
    assert smooth_main(base + ["--skip-existing"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    assert int(load_result(out).extras["window"]) == 10
    # no smoother ran, no window recorded
    off = tmp_path / "off.npz"
    assert smooth_main([str(src), "--out", str(off), "--refine", "off", "--quiet"]) == 0
    assert "window" not in load_result(off).extras
    np.testing.assert_array_equal(load_result(off).raw_camera, load_result(out).raw_camera)
