"""Every long command refuses an output it cannot write *before* its work, in one line: the
results of an hour of evaluation or training are not computed for nowhere."""

import time
from pathlib import Path

import pytest

from hybrid_vb.bench import main as bench_main
from hybrid_vb.data.cli import main as data_main
from hybrid_vb.evaluate import main as evaluate_main
from hybrid_vb.npzio import check_writable
from hybrid_vb.score import main as score_main
from hybrid_vb.train import main as train_main


@pytest.fixture
def blocker(tmp_path):
    p = tmp_path / "a_file"  # a file where a folder is needed
    p.write_text("x")
    return p


@pytest.mark.parametrize("name,main,argv", [
    ("evaluate", evaluate_main, ["--table", "network", "--max-sequences", "1",
                                 "--protocols", "one-step", "--conditions", "ideal",
                                 "--out", "{b}/res"]),
    ("bench", bench_main, ["--only-stream", "--out", "{b}/res"]),
    ("train", train_main, ["--scene", "hotel", "--split", "intra", "--minutes", "0.01",
                           "--out", "{b}/model.pt"]),
    ("train loss log", train_main, ["--scene", "hotel", "--split", "intra", "--minutes", "0.01",
                                    "--out", "{t}/model.pt", "--loss-log", "{b}/log.jsonl"]),
    ("score", score_main, ["{t}", "{t}", "--json", "{b}/score.json"]),
    ("data build", data_main, ["build", "--scene", "hotel", "--condition", "ideal", "--split",
                               "intra", "--part", "val", "--out", "{b}/seqs", "--quiet"]),
    ("data build, every part", data_main, ["build", "--scene", "hotel", "--condition", "ideal",
                                           "--split", "intra", "--out", "{b}", "--quiet"]),
])
def test_refused_before_the_work(tmp_path, blocker, capsys, name, main, argv):
    argv = [a.format(b=blocker, t=tmp_path) for a in argv]
    t0 = time.perf_counter()
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert err.count("\n") == 0 and "Traceback" not in err, err
    assert f"{blocker} is a file, not a folder" in err and err.startswith("error: --"), err
    assert err.split()[1] in argv  # names the flag it came from
    assert time.perf_counter() - t0 < 30  # no rendering, no training, no measuring ran
    assert not (tmp_path / "model.pt").exists()


def test_check_writable(tmp_path):
    check_writable(tmp_path / "new" / "deeper", "--out x")  # made, and writable
    assert (tmp_path / "new" / "deeper").is_dir()
    assert [p.name for p in (tmp_path / "new" / "deeper").iterdir()] == []  # no probe left
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(Exception, match=r"^--out y: .*f is a file, not a folder$"):
        check_writable(f / "sub", "--out y")


def test_calibration_names_a_missing_checkpoint(tmp_path, capsys):
    from hybrid_vb.calibration.cli import main as calibration_main

    missing = tmp_path / "none.pt"
    assert calibration_main([str(missing)]) == 2
    assert capsys.readouterr().err.strip() == f"error: {missing}: no such file"
    assert calibration_main([str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == (f"error: {tmp_path}: is a folder, not a "
                                               "checkpoint file")


def test_a_file_in_the_way_of_a_written_file(tmp_path, blocker, capsys):
    """Any output path (here export-mot's) under a file: the file named, not "File exists"."""
    from pathlib import Path

    seq = Path(__file__).resolve().parents[1] / "examples" / "hotel_ideal.npz"
    assert data_main(["export-mot", str(seq), "--out", str(blocker / "m.txt")]) == 2
    assert capsys.readouterr().err.strip() == (f"error: {blocker / 'm.txt'}: {blocker} is a "
                                               "file, not a folder")


def test_a_failed_write_names_the_file_asked_for(tmp_path, monkeypatch, capsys):
    """A folder that refuses the temporary file, or a disk that fills while writing: the
    one-line error names the output the user gave, not the hidden ``.NAME.*.tmp``, and no
    temporary file is left behind."""
    import errno
    import tempfile

    from hybrid_vb.errors import run_cli
    from hybrid_vb.npzio import write_atomic, write_text_atomic

    out = tmp_path / "tracks.csv"

    def full(fh):
        raise OSError(errno.ENOSPC, "No space left on device")

    assert run_cli(lambda a: write_atomic(out, full), None) == 2
    assert capsys.readouterr().err.strip() == f"error: {out}: No space left on device"
    assert list(tmp_path.iterdir()) == []
    deep = tmp_path / "made" / "for" / "it.csv"  # the folders a failed write made go too
    assert run_cli(lambda a: write_atomic(deep, full), None) == 2
    capsys.readouterr()
    assert list(tmp_path.iterdir()) == []

    def refuse(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied",
                              str(tmp_path / ".tracks.csv.x.tmp"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    assert run_cli(lambda a: write_text_atomic(out, "x"), None) == 2
    assert capsys.readouterr().err.strip() == f"error: {out}: Permission denied"
    assert list(tmp_path.iterdir()) == []


def test_an_output_over_an_input_or_another_output_is_refused(tmp_path, capsys):
    """smooth --out INPUT, --plot over the table, export --csv X --tum X, import-mot --out
    TRACKS, export-mot --out INPUT: each refused in one line, the file untouched."""
    import shutil
    from pathlib import Path

    from hybrid_vb.data.cli import main as data_main
    from hybrid_vb.export import main as export_main
    from hybrid_vb.smooth import main as smooth_main

    root = Path(__file__).resolve().parents[1] / "examples"
    seq = tmp_path / "s.npz"
    shutil.copy(root / "students_noisy.npz", seq)
    mot = tmp_path / "t.mot.txt"
    shutil.copy(root / "students_25fps.mot.txt", mot)
    before = {p: p.read_bytes() for p in (seq, mot)}
    cam = ["--intrinsics", "1000", "1000", "640", "360", "--image-size", "1280", "720",
           "--camera-height", "1.6"]
    cases = [
        (smooth_main, [str(seq), "--out", str(seq)]),
        (smooth_main, [str(seq), "--out", str(tmp_path / "r.npz"), "--plot",
                       str(tmp_path / "x.png"), "--json", str(tmp_path / "x.png")]),
        (export_main, [str(seq), "--csv", str(tmp_path / "x"), "--tum", str(tmp_path / "x")]),
        (export_main, [str(seq), "--csv", str(seq)]),
        (data_main, ["import-mot", str(mot), "--fps", "25", *cam, "--out", str(mot)]),
        (data_main, ["export-mot", str(seq), "--out", str(seq)]),
        (data_main, ["upsample", str(seq), "--factor", "2", "--out", str(tmp_path)]),
    ]
    for fn, argv in cases:
        assert fn(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "which it would overwrite" in err[0], (argv, err)
    assert {p: p.read_bytes() for p in before} == before
    assert not any((tmp_path / x).exists() for x in ("x", "r.npz", "x.png"))


def test_json_outputs_are_strict_json():
    """NaN and infinities are null (a strict parser rejects a bare NaN); numpy values plain."""
    import json

    import numpy as np

    from hybrid_vb.npzio import json_text

    text = json_text({"a": float("nan"), "b": [np.float32(1.5), np.inf, np.int64(3)],
                      "c": np.array([[1.0, np.nan]]), "d": {1: True, "e": None}})

    def refuse(name):
        raise ValueError(name)

    back = json.loads(text, parse_constant=refuse)
    assert back == {"a": None, "b": [1.5, None, 3], "c": [[1.0, None]],
                    "d": {"1": True, "e": None}}


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_a_folder_that_exists_but_takes_no_files_is_named_so(capsys):
    """/proc refuses new files with ENOENT, which read as "No such file or directory"."""
    from hybrid_vb.smooth import main as smooth_main

    ex = Path(__file__).resolve().parents[1] / "examples" / "hotel_ideal.npz"
    assert smooth_main([str(ex), "--out", "/proc/x.npz", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "cannot write to the folder /proc (the folder exists but takes no new files)" in err


def test_bad_checkpoint_files_are_one_line_errors_naming_the_option(tmp_path, capsys):
    """A folder, a text file, a truncated archive, a bare tensor, a dict without a config: each
    one line naming the option it came from (smooth's --checkpoint, train's --init, bench's
    --checkpoint), no torch warning or traceback."""
    import torch

    from hybrid_vb.bench import main as bench_main
    from hybrid_vb.estimator import DEFAULT_CHECKPOINT
    from hybrid_vb.smooth import main as smooth_main
    from hybrid_vb.train import main as train_main

    ex = Path(__file__).resolve().parents[1] / "examples" / "hotel_ideal.npz"
    (tmp_path / "text.pt").write_text("hello\n")
    data = DEFAULT_CHECKPOINT.read_bytes()
    (tmp_path / "trunc.pt").write_bytes(data[: len(data) // 2])
    torch.save(torch.zeros(3), tmp_path / "tensor.pt")
    blob = torch.load(DEFAULT_CHECKPOINT, weights_only=True)
    torch.save({k: v for k, v in blob.items() if k != "config"}, tmp_path / "noconfig.pt")
    torch.save({k: v for k, v in blob.items() if k != "state_dict"}, tmp_path / "noweights.pt")
    (tmp_path / "folder.pt").mkdir()
    said = {"folder.pt": "is a folder, not a checkpoint file",
            "text.pt": "not a readable checkpoint", "trunc.pt": "not a readable checkpoint",
            "tensor.pt": "not a hybrid_vb checkpoint",
            "noconfig.pt": "its training config is missing or malformed",
            "noweights.pt": "holds no weights"}
    for name, what in said.items():
        ck = tmp_path / name
        assert smooth_main([str(ex), "--checkpoint", str(ck), "--out", str(tmp_path / "o.npz"),
                            "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: --checkpoint {ck}: {what}") and err.count("\n") == 1, err
    bad = tmp_path / "text.pt"
    assert train_main(["--scene", "hotel", "--split", "intra", "--out", str(tmp_path / "m.pt"),
                       "--init", str(bad), "--steps", "1"]) == 2
    assert capsys.readouterr().err.startswith(f"error: --init {bad}: not a readable checkpoint")
    assert bench_main(["--checkpoint", str(bad), "--only-stream", "--out",
                       str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --checkpoint {bad}: not a readable") and "Traceback" not in err
    assert not (tmp_path / "o.npz").exists() and not (tmp_path / "m.pt").exists()


def test_evaluate_refused_for_its_checkpoints_makes_no_out_folder(tmp_path, capsys):
    out = tmp_path / "res" / "max1"
    assert evaluate_main(["--checkpoints", str(tmp_path / "none"), "--max-sequences", "1",
                          "--out", str(out)]) == 2
    assert capsys.readouterr().err.startswith(f"error: --checkpoints {tmp_path / 'none'}: ")
    assert not (tmp_path / "res").exists()


def test_a_truncated_checkpoint_reads_as_damaged_or_truncated_wherever_it_is_cut(tmp_path):
    # cut inside the zip's members torch.load said 'OSError: [Errno 22] Invalid argument', cut
    # elsewhere 'RuntimeError: PytorchStreamReader failed ...': the same words for each now
    from hybrid_vb.errors import ConfigError
    from hybrid_vb.estimator import DEFAULT_CHECKPOINT
    from hybrid_vb.model.checkpoint import load_checkpoint

    data = DEFAULT_CHECKPOINT.read_bytes()
    ck = tmp_path / "cut.pt"
    for n in (0, 10, 100, 5000, 20000, len(data) // 2, len(data) - 1):
        ck.write_bytes(data[:n])
        with pytest.raises(ConfigError) as err:
            load_checkpoint(ck, name="--init")
        assert str(err.value) == (f"--init {ck}: not a readable checkpoint (not a file "
                                  "torch.save wrote, or a damaged or truncated one)"), n


@pytest.mark.parametrize("command, kind", [("import-mot", "SEQ.npz"), ("export-mot", "TRACKS.txt"),
                                           ("add-odometry", "OUT.npz")])
def test_a_folder_given_as_a_data_commands_out_file(tmp_path, capsys, command, kind):
    """It said only "error: DIR: Is a directory"; now the option, and that a file is wanted."""
    ex = Path(__file__).resolve().parents[1] / "examples"
    argv = {"import-mot": [str(ex / "students_25fps.mot.txt"), "--fps", "25", "--intrinsics",
                           "369.5", "369.5", "640", "360", "--image-size", "1280", "720",
                           "--camera-height", "1.6"],
            "export-mot": [str(ex / "hotel_ideal.npz")],
            "add-odometry": [str(ex / "students_wheel.npz"), "--tum",
                             str(ex / "students_wheel.tum"), "--sigma", "0.1", "0.1", "0.1"]}
    assert data_main([command, *argv[command], "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err == (f"error: --out {tmp_path}: is a folder; give a file name "
                                       f"({kind})\n")
    if Path("/proc/self").is_dir():  # and a folder that takes no files, before the work
        assert data_main([command, *argv[command], "--out", "/proc/x.out"]) == 2
        assert "cannot write to the folder /proc" in capsys.readouterr().err
