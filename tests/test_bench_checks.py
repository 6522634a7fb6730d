"""bench's own checks: a checkpoint whose refine fails is said in the tables and warned about
(it printed normal-looking timings, exit 0), an uncalibrated one is warned about as smooth
warns, a refused run leaves no --out folder, and a table that cannot be written is one line
after the tables are printed."""

import subprocess
import sys
from pathlib import Path

import torch

from hybrid_vb.bench import main as bench_main
from hybrid_vb.estimator import DEFAULT_CHECKPOINT, uncalibrated_note

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--peds", "5", "--windows", "5", "--frames", "5", "--memory-frames", "20",
        "--stream-peds", "5", "--stream-frames", "5", "--stream-memory-frames", "20"]


def _variant(tmp_path, name, **changes):
    blob = torch.load(DEFAULT_CHECKPOINT, weights_only=True)
    blob.update(changes)
    ck = tmp_path / name
    torch.save(blob, ck)
    return ck


def test_a_refine_that_fails_is_said_in_the_tables_and_warned(tmp_path, capsys):
    # finite weights so huge that the network's outputs overflow (NaN weights are refused at
    # load, tests/test_checkpoint_files.py): the checkpoint loads, every refine fails
    blob = torch.load(DEFAULT_CHECKPOINT, weights_only=True)
    huge = {k: torch.full_like(v, 1e30) if v.is_floating_point() else v
            for k, v in blob["state_dict"].items()}
    ck = _variant(tmp_path, "huge.pt", state_dict=huge)
    out = tmp_path / "b"
    assert bench_main(["--checkpoint", str(ck), *TINY, "--out", str(out)]) == 0
    err = capsys.readouterr().err
    md = (out / "bench.md").read_text()
    for rows in ("latency", "streaming"):
        said = "the refine failed on "
        assert f"warning: {said}" in err and f"frames of the {rows} rows" in err
        assert f"frames of the {rows} rows (the smoother fell back" in md
    assert "(refine failed on 10 of 11 frames) |" in md
    assert "keyframes) |" in md
    # the mirror-averaged network's Cholesky of NaN covariances: a LinAlgError traceback
    assert "throughput: n/a (the network fails on those frames) frames/s" in md


def test_an_uncalibrated_checkpoint_is_warned_about(tmp_path, capsys):
    ck = _variant(tmp_path, "uncal.pt", calibration={})
    assert bench_main(["--checkpoint", str(ck), "--only-stream", *TINY, "--out",
                       str(tmp_path / "b")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0] == f"warning: {uncalibrated_note(ck)}"


def test_a_refused_run_makes_no_out_folder(tmp_path, capsys):
    out = tmp_path / "bo" / "sub"
    assert bench_main(["--checkpoint", str(tmp_path / "missing.pt"), "--out", str(out)]) == 2
    assert capsys.readouterr().err == (f"error: --checkpoint {tmp_path / 'missing.pt'}: no "
                                       "such file\n")
    assert not (tmp_path / "bo").exists()


def test_a_table_that_cannot_be_written_is_one_line_after_it_is_printed(tmp_path):
    # a file-size limit fails the real write as a full disk does: it was an OSError traceback
    out = tmp_path / "b"
    code = ("import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
            "resource.setrlimit(resource.RLIMIT_FSIZE, (300, 300)); "
            "from hybrid_vb.bench import main; sys.exit(main(sys.argv[1:]))")
    r = subprocess.run([sys.executable, "-c", code, "--only-stream", *TINY, "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin",
                            "PYTHONDONTWRITEBYTECODE": "1"}, timeout=300)
    assert r.returncode == 2, r.stderr
    assert r.stderr.splitlines()[-1] == (f"error: --out {out}: cannot write bench_stream.md "
                                         "(File too large); the tables are printed above")
    assert "Traceback" not in r.stderr and "| N visible |" in r.stdout
    assert not out.exists()  # nothing written: the folder made for it is gone too
