"""evaluate's command line: --checkpoints is a folder (said in one line when it is not), a bad
model in it is named as one of --checkpoints (evaluate has no --checkpoint), and a refine
model without a smoother calibration is warned about as smooth warns. All answered before
any data is rendered."""

import json
import re
import shutil

import pytest
import torch

from hybrid_vb import evaluate as E
from hybrid_vb.errors import ConfigError
from hybrid_vb.estimator import DEFAULT_CHECKPOINT, uncalibrated_note

QUICK = ["--table", "refine", "--max-sequences", "1", "--protocols", "one-step",
         "--conditions", "ideal"]


def test_checkpoints_must_be_a_folder(tmp_path, capsys):
    out = tmp_path / "res"
    for given, said in ((DEFAULT_CHECKPOINT, "not a folder; evaluate reads a folder of "
                         "checkpoints by their shipped names (score the results of smooth "
                         "--checkpoint FILE with python -m hybrid_vb.score)"),
                        (tmp_path / "none", "no such folder")):
        assert E.main(QUICK + ["--checkpoints", str(given), "--out", str(out)]) == 2
        assert capsys.readouterr().err == f"error: --checkpoints {given}: {said}\n"
        assert not out.exists()


def test_a_damaged_model_is_named_as_one_of_checkpoints(tmp_path, capsys):
    folder = tmp_path / "cks"
    folder.mkdir()
    ck = folder / E.REFINE_DEFAULT
    ck.write_bytes(DEFAULT_CHECKPOINT.read_bytes()[:5000])
    out = tmp_path / "res"
    assert E.main(QUICK + ["--checkpoints", str(folder), "--out", str(out)]) == 2
    assert capsys.readouterr().err == (f"error: --checkpoints {ck}: not a readable checkpoint "
                                       "(not a file torch.save wrote, or a damaged or "
                                       "truncated one)\n")
    assert not out.exists()
    # the network table's own load, and the refine table's Estimator, say the same
    with pytest.raises(ConfigError, match="^" + re.escape(f"--checkpoints {ck}: not a readable")):
        E.evaluate_network(ck, [], "one-step")
    with pytest.raises(ConfigError, match="^" + re.escape(f"--checkpoints {ck}: not a readable")):
        E.evaluate_refine(ck, [], "one-step")


def test_an_uncalibrated_refine_model_is_warned_about_as_smooth_does(tmp_path, capsys):
    folder = tmp_path / "cks"
    folder.mkdir()
    ck = folder / E.REFINE_DEFAULT
    blob = torch.load(DEFAULT_CHECKPOINT, weights_only=True)
    torch.save({**blob, "calibration": {}}, ck)
    blocker = tmp_path / "a_file"  # --out refused next: the warning comes before the work
    blocker.write_text("x")
    assert E.main(QUICK + ["--checkpoints", str(folder), "--out", str(blocker / "res")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0] == f"warning: {uncalibrated_note(ck)}"
    assert err[0] == ("warning: " + f"{ck} carries no smoother calibration, so the refined "
                      "estimate uses default noise and may be worse than the network alone; "
                      f"calibrate it: python -m hybrid_vb.calibration {ck}")
    assert len(err) == 2 and err[1].startswith(f"error: --out {blocker / 'res'}: ")
    # a calibrated one: no warning
    shutil.copy(DEFAULT_CHECKPOINT, ck)
    assert E.main(QUICK + ["--checkpoints", str(folder), "--out", str(blocker / "res")]) == 2
    assert capsys.readouterr().err.startswith("error: --out ")


def test_a_negative_odometry_seed_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        E.main(QUICK + ["--odometry", "wheel", "--odometry-seed", "-1", "--out",
                        str(tmp_path / "res")])
    assert exit_.value.code == 2
    assert "--odometry-seed must be >= 0, got -1" in capsys.readouterr().err
    assert not (tmp_path / "res").exists()


def test_each_table_says_how_many_sequences_it_pooled(tmp_path, capsys):
    out = tmp_path / "res"
    assert E.main(QUICK + ["--max-sequences", "2", "--out", str(out)]) == 0
    md = (out / "table_refine.md").read_text()
    assert md.rstrip().endswith("Test sequences per scene: hotel 2, eth 2, students 2.")
    assert capsys.readouterr().out == md + "\n"  # printed as written
    data = json.loads((out / "table_refine.json").read_text())
    cells = data["refine"]["one-step/ideal"]
    assert {s: cells[s]["refine-on"]["n_sequences"] for s in cells} == dict.fromkeys(
        ("hotel", "eth", "students"), 2)


def test_a_one_step_refine_table_with_odometry_has_no_odometry_rows(tmp_path, capsys):
    """One-step reads no odometry: its rows were dead reckoning scored one-step and a 'no
    odometry' run equal to refine-on; now none, and the table says why."""
    out = tmp_path / "res"
    assert E.main(QUICK + ["--odometry", "wheel", "--out", str(out)]) == 0
    md = (out / "table_refine_wheel.md").read_text()
    assert ("One-step: the simulated wheel readings are not used (each frame starts from the "
            "true pose of the frame before): no odometry rows.") in md
    assert ", odometry alone |" not in md and ", refine-on, no odometry |" not in md
    cells = json.loads((out / "table_refine_wheel.json").read_text())["refine"]["one-step/ideal"]
    assert cells and all(set(c) & set(E.ODOMETRY_ROWS) == set() for c in cells.values())


def test_a_row_that_pooled_fewer_sequences_is_named():
    rows = {"hybrid": {"hotel": {"n_sequences": 3}, "eth": {"n_sequences": 2}},
            "odometry alone": {"hotel": {"n_sequences": 1}, "eth": {"n_sequences": 2}},
            "note only": {"hotel": {"note": "n/a"}}}
    assert E._counts_line(rows) == ("\n\nTest sequences per scene: hotel 3, eth 2 (odometry "
                                    "alone: hotel 1, eth 2).")
    assert E._counts_line({"x": {"hotel": {"note": "n/a"}}}) == ""


def test_every_checkpoint_the_table_reads_is_checked_before_the_work(tmp_path, capsys,
                                                                      monkeypatch):
    # a damaged network-table model failed when its row was reached, the rows computed
    # before it discarded
    folder = tmp_path / "cks"
    folder.mkdir()
    shutil.copy(E.CK_DIR / "tm_i_hotel_noisy.pt", folder / "tm_i_hotel_noisy.pt")
    bad = folder / "abl_noreproj_hotel_noisy.pt"  # a later row than TransMotion-I's
    bad.write_bytes(DEFAULT_CHECKPOINT.read_bytes()[:5000])

    def render(*args):
        raise AssertionError("test data rendered before the checkpoints were checked")

    monkeypatch.setattr(E, "test_sequences", render)
    out = tmp_path / "res"
    argv = ["--table", "network", "--max-sequences", "1", "--protocols", "one-step",
            "--conditions", "ideal", "--checkpoints", str(folder), "--out", str(out)]
    assert E.main(argv) == 2
    assert capsys.readouterr().err == (f"error: --checkpoints {bad}: not a readable checkpoint "
                                       "(not a file torch.save wrote, or a damaged or "
                                       "truncated one)\n")
    assert not out.exists()
    # a TransMotion model under a refine-table name: refused now, not at its row
    tm = tmp_path / "tm"
    tm.mkdir()
    shutil.copy(E.CK_DIR / "tm_i_hotel_noisy.pt", tm / E.REFINE_DEFAULT)
    assert E.main(QUICK + ["--checkpoints", str(tm), "--out", str(out)]) == 2
    assert capsys.readouterr().err == (f"error: --checkpoints {tm / E.REFINE_DEFAULT}: a "
                                       "TransMotion model estimates no camera; the refine table "
                                       "needs a ViewBirdiformer checkpoint\n")


def test_a_ray_address_that_takes_no_connection_is_refused_before_the_work(tmp_path, capsys,
                                                                           monkeypatch):
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]

    def render(*args):
        raise AssertionError("test data rendered before --ray was checked")

    monkeypatch.setattr(E, "test_sequences", render)
    out = tmp_path / "res"
    assert E.main(QUICK + ["--ray", f"127.0.0.1:{port}", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --ray 127.0.0.1:{port}: cannot reach 127.0.0.1:{port} (")
    assert err.count("\n") == 1 and not out.exists()
    from hybrid_vb.calibration.cli import main as calibration_main

    ck = tmp_path / "m.pt"
    shutil.copy(DEFAULT_CHECKPOINT, ck)
    assert calibration_main([str(ck), "--ray", f"127.0.0.1:{port}"]) == 2
    got = capsys.readouterr()
    assert got.out == "" and got.err.startswith(f"error: --ray 127.0.0.1:{port}: cannot reach")


def test_the_odometry_help_names_the_files_written(capsys):
    with pytest.raises(SystemExit):
        E.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    # with the default --table both the tables are table_<kind>.md / .json
    assert "table_<kind> with --table both, the default" in text
    assert "table_refine_<kind> with --table refine" in text
