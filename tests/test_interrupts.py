"""Ctrl-C on the long commands (train, calibration, evaluate): one line saying what was kept or
that nothing was written, exit 130, no traceback, no empty folder left behind. Each command
runs in a process group of its own and gets SIGINT there, as from a terminal (its worker
processes get it too)."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _interrupt_when(cmd, ready, tmp_path, after=0.0):
    """Run ``cmd``; once ``ready(pid, stdout_text, stderr_text)`` is true (and ``after``
    seconds more) send SIGINT to its process group. Returns ``(returncode, stderr)``."""
    out, err = tmp_path / "stdout.txt", tmp_path / "stderr.txt"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    with open(out, "w") as fo, open(err, "w") as fe:
        # a launcher that ignores SIGINT passes that on, and Python then installs no
        # KeyboardInterrupt handler: restore it (as test_crashproof does)
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=fo, stderr=fe, env=env,
                                start_new_session=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if ready(proc.pid, out.read_text(), err.read_text()):
                break
            time.sleep(0.02)
        assert proc.poll() is None, f"ended before the interrupt: {err.read_text()}"
        time.sleep(after)
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=60)
    return proc.returncode, err.read_text()


def _has_children(pid) -> bool:
    children = Path(f"/proc/{pid}/task/{pid}/children")
    if not children.exists():
        pytest.skip("no /proc/PID/task/PID/children here to see the worker processes")
    return children.read_text().strip() != ""


def _last_line(err):
    assert "Traceback" not in err, err
    return err.strip().splitlines()[-1]


def test_train_interrupted_names_the_checkpoint_kept(tmp_path):
    out = tmp_path / "m.pt"
    cmd = [sys.executable, "-m", "hybrid_vb.train", "--scene", "hotel", "--split", "intra",
           "--out", str(out), "--max-sequences", "1", "--steps", "100000", "--eval-every", "1",
           "--batch", "8", "--quiet"]
    rc, err = _interrupt_when(cmd, lambda pid, o, e: out.exists(), tmp_path)
    assert rc == 130
    line = _last_line(err)
    assert line.startswith(f"interrupted; the best checkpoint so far is kept: {out} (step ")
    from hybrid_vb.model import load_checkpoint

    step = load_checkpoint(out)[3]["step"]  # the file is whole, and the step said is its own
    assert line == f"interrupted; the best checkpoint so far is kept: {out} (step {step})"


def test_calibration_interrupted_leaves_the_checkpoint_as_it_was(tmp_path):
    from hybrid_vb.estimator import DEFAULT_CHECKPOINT

    ck = shutil.copy(DEFAULT_CHECKPOINT, tmp_path / "vb.pt")
    before = ck.read_bytes()
    cmd = [sys.executable, "-m", "hybrid_vb.calibration", str(ck), "--max-sequences", "1"]
    rc, err = _interrupt_when(cmd, lambda pid, o, e: o.strip() != "", tmp_path)  # its first fit
    assert rc == 130
    assert _last_line(err) == f"interrupted; {ck} left as it was"
    assert ck.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir() if p.suffix == ".tmp"] == []


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_evaluate_interrupted_writes_nothing_and_leaves_no_folder(tmp_path, jobs):
    res = tmp_path / "res" / "quick"
    cmd = [sys.executable, "-m", "hybrid_vb.evaluate", "--table", "refine", "--max-sequences",
           "1", "--protocols", "one-step", "--conditions", "ideal", "--out", str(res),
           "--jobs", jobs]
    # serial: as soon as --out is made (the work starts); --jobs 2: while its workers run
    ready = ((lambda pid, o, e: res.is_dir()) if jobs == "1" else
             (lambda pid, o, e: _has_children(pid)))
    rc, err = _interrupt_when(cmd, ready, tmp_path)
    assert rc == 130
    assert _last_line(err) == ("interrupted; no table written (evaluate writes its tables "
                               "once all are computed)")
    assert not (tmp_path / "res").exists()  # the folders it made, empty, are gone
