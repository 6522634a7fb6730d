"""smooth's options that only go together: which the result records, which ``--skip-existing``
compares, and which are refused (one line, before any work) where they would do nothing."""

from pathlib import Path

import numpy as np
import pytest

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


REFINE_OFF_REFUSED = [["--window", "3"], ["--speed-prior", "on"], ["--speed-prior", "off"],
                      ["--speed-prior", "default"], ["--odometry-ramps", "scaled"],
                      ["--batch-solve", "stop"], ["--robust-motion", "on"]]
ONE_STEP_REFUSED = [["--jump-gate", "on"], ["--jump-gate", "off"], ["--speed-prior", "on"],
                    ["--window", "3"], ["--odometry-ramps", "yaw"], ["--robust-motion", "on"],
                    ["--batch-solve", "gn"]]


@pytest.mark.parametrize("base,extra,needs", [
    *(pytest.param(["--refine", "off"], extra, "needs --refine on",
                   id="refine-off " + " ".join(extra)) for extra in REFINE_OFF_REFUSED),
    *(pytest.param(["--protocol", "one-step"], extra, "needs --protocol rollout",
                   id="one-step " + " ".join(extra))
      for extra in REFINE_OFF_REFUSED + ONE_STEP_REFUSED)])
def test_an_option_the_run_would_not_use_is_refused_before_the_work(tmp_path, capsys, base,
                                                                    extra, needs):
    """With --refine off no smoother runs; the one-step protocol's graph of three frames has
    no window, odometry factors, speed prior, batch or jump gate: such an option is one line
    naming it, before anything is read, not a result that says it was used."""
    src = short_copy(HOTEL, tmp_path / "h.npz")
    rc = smooth_main([str(src), "--out", str(tmp_path / "r.npz"), *base, *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err == err.splitlines()[0], err
    assert err.startswith(f"error: --{extra[0][2:]} {extra[1]} {needs}"), err
    assert not (tmp_path / "r.npz").exists()


def test_the_options_a_run_uses_are_taken_with_refine_off_and_one_step(tmp_path):
    src = short_copy(HOTEL, tmp_path / "h.npz")
    runs = {"off": ["--refine", "off"], "off_gate": ["--refine", "off", "--jump-gate", "on"],
            "one": ["--protocol", "one-step"], "one_off": ["--protocol", "one-step",
                                                            "--refine", "off"]}
    for name, extra in runs.items():
        assert smooth_main([str(src), "--out", str(tmp_path / f"{name}.npz"), "--quiet",
                            *extra]) == 0, name
        ex = load_result(tmp_path / f"{name}.npz").extras
        assert (str(ex["speed_prior"]), str(ex["odometry_ramps"]), str(ex["robust_motion"]),
                str(ex["jump_gate"])) == ("default", "fixed", "default",
                                          "on" if name == "off_gate" else "off"), name


def test_the_library_refuses_a_one_step_run_of_options_it_cannot_apply():
    from hybrid_vb.errors import ConfigError
    from hybrid_vb.estimator import ONE_STEP_CHECKPOINT, Estimator

    seq = load_sequence(HOTEL).first_frames(4)
    for kw in ({"jump_gate": True}, {"speed_prior": "on"}, {"odometry_ramps": "scaled"}):
        est = Estimator(ONE_STEP_CHECKPOINT, **kw)
        with pytest.raises(ConfigError, match="need protocol 'rollout'"):
            est.run(seq, "one-step", True)
    assert np.isfinite(Estimator(ONE_STEP_CHECKPOINT).run(seq, "one-step", True)[0].camera).all()
