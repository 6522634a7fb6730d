"""Issue 14, scale out: one backend (this process, worker processes, Ray) for smooth, evaluate
and calibration; the same result files whatever the backend; a failing sequence or a dying
worker never stops the others."""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb import parallel
from hybrid_vb.errors import ConfigError
from hybrid_vb.sequence import load_sequence, save_sequence
from hybrid_vb.smooth import main as smooth_main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def square(state, x):
    if x == "bad":
        raise ValueError("not a number")
    return (state or 0) + x * x


def die_on(state, x):
    if x == 3:
        os._exit(1)  # the worker process dies, as on a segfault or the OOM killer
    return x


def slow_square(state, x):
    time.sleep(0.01 * (x % 3))  # finishing out of order
    return x * x


@pytest.mark.parametrize("jobs", [1, 2])
def test_run_returns_every_value_and_failure_by_index(jobs):
    got = dict(parallel.run(square, [1, 2, "bad", 4], jobs, setup=int, setup_args=(10,)))
    assert got[0] == 11 and got[1] == 14 and got[3] == 26
    assert isinstance(got[2], parallel.TaskFailure)
    assert got[2].message == "ValueError: not a number"


def test_ordered_and_lazy():
    consumed = []

    def tasks():
        for x in range(12):
            consumed.append(x)
            yield x

    it = parallel.run(slow_square, tasks(), 2, ordered=True)
    first = next(it)
    # at most twice as many tasks as workers are taken before the first result
    assert first == (0, 0) and len(consumed) <= 2 * 2 + 2
    rest = list(it)
    assert [i for i, _ in rest] == list(range(1, 12)) and all(v == i * i for i, v in rest)


def test_a_dying_worker_fails_its_task_only():
    got = dict(parallel.run(die_on, range(8), 2))
    assert sorted(got) == list(range(8))
    assert isinstance(got[3], parallel.TaskFailure) and "died" in got[3].message
    assert all(got[i] == i for i in range(8) if i != 3)


def pid_then_sleep(state, x):
    if x > 0:
        time.sleep(120)  # a whole long sequence
    return os.getpid()


def test_stopping_the_run_stops_the_tasks_in_flight():
    """Ctrl-C (or a caller that stops reading) ends the run at once: the workers' running and
    queued tasks are not waited for, and the workers are gone. Before, the pool's shutdown
    waited for them (a sequence each)."""
    it = parallel.run(pid_then_sleep, range(6), 2)
    _, pid = next(it)
    t0 = time.monotonic()
    it.close()  # what a KeyboardInterrupt inside the loop does to the generator
    assert time.monotonic() - t0 < 60
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def sigint_ignored(state, x):
    import signal

    return signal.getsignal(signal.SIGINT) == signal.SIG_IGN


def test_ctrl_c_is_left_to_the_caller_and_its_pipes_cannot_kill_it():
    """Ctrl-C reaches every process of the group: a worker that stopped itself broke the
    pool under the caller, and a CLI (SIGPIPE at its default action, errors.quiet_pipe)
    then died of SIGPIPE writing to the dead workers' pipes, before its one line."""
    import signal

    got = dict(parallel.run(sigint_ignored, range(4), 2))
    assert got == {i: True for i in range(4)}  # the workers leave Ctrl-C to the caller
    old = signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # as quiet_pipe leaves it
    try:
        it = parallel.run(pid_then_sleep, range(4), 2)
        next(it)
        it.close()  # the caller stops the run (Ctrl-C): the workers are terminated
        assert signal.getsignal(signal.SIGPIPE) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGPIPE, old)


def test_a_ctrl_c_while_the_workers_are_forked_is_raised_after_it():
    # CPython drops a KeyboardInterrupt raised in fork's after-fork callbacks: one that came
    # while the pool forked its workers was lost and the run went on to its end
    import signal

    reached = []
    with pytest.raises(KeyboardInterrupt):
        with parallel._held_interrupt():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            reached.append(True)
    assert reached == [True] and signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_failing_setup_fails_every_task_with_its_message():
    got = dict(parallel.run(square, [1, 2], 2, setup=int, setup_args=("x",)))
    assert all(isinstance(v, parallel.TaskFailure) and "invalid literal" in v.message
               for v in got.values())


def test_bad_backend_arguments_are_one_line_errors(capsys):
    with pytest.raises(ConfigError, match="--jobs"):
        parallel.Backend(jobs=0)
    rc = smooth_main([str(EXAMPLES / "hotel_ideal.npz"), "--jobs", "0"])
    assert rc == 2 and "--jobs must be a positive integer" in capsys.readouterr().err
    # an address nobody listens on: one line within seconds, not Ray's minutes of retries
    t0 = time.perf_counter()
    rc = smooth_main([str(EXAMPLES / "hotel_ideal.npz"), "--ray", "127.0.0.1:9", "--out",
                      "unused.npz"])
    err = capsys.readouterr().err
    assert rc == 2 and "--ray 127.0.0.1:9: cannot reach 127.0.0.1:9" in err
    assert time.perf_counter() - t0 < 30
    with pytest.raises(ConfigError, match="expected auto, local"):
        parallel.ray_init("nonsense")


def _short(src, T):
    seq = load_sequence(src)
    keys = ("boxes", "gt_camera", "gt_positions", "frame_ids")
    cut = {k: getattr(seq, k)[:T].copy() for k in keys}
    if seq.odometry is not None:  # a reading per step: T - 1 of them
        cut["odometry"] = seq.odometry[:T - 1].copy()
    return replace(seq, **cut)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("seqs")
    srcs = sorted(EXAMPLES.glob("*.npz"))
    for i in range(5):
        save_sequence(_short(srcs[i % len(srcs)], 6 + 2 * i), d / f"s{i}.npz")
    return d


def _same_files(a: Path, b: Path, tol: float) -> int:
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    for name in names:
        x, y = np.load(a / name, allow_pickle=False), np.load(b / name, allow_pickle=False)
        assert sorted(x.files) == sorted(y.files), name
        for k in x.files:
            if k.startswith("timing_"):  # wall-clock milliseconds
                continue
            u, v = x[k], y[k]
            if u.dtype.kind == "f":
                np.testing.assert_allclose(u, v, rtol=0, atol=tol, err_msg=f"{name} {k}")
            else:
                assert np.array_equal(u, v), f"{name} {k}"
    return len(names)


@pytest.fixture(scope="module")
def serial_results(folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    assert smooth_main([str(folder), "--out", str(out), "--quiet"]) == 0
    return out


def test_jobs_2_writes_the_serial_files(folder, serial_results, tmp_path, capsys):
    out = tmp_path / "j2"
    assert smooth_main([str(folder), "--out", str(out), "--jobs", "2"]) == 0
    cap = capsys.readouterr()
    assert "5 sequences on 2 worker processes" in cap.err and "wrote 5 result files" in cap.out
    assert _same_files(serial_results, out, tol=0.0) == 5  # bit for bit


def test_jobs_2_a_failing_and_a_dying_sequence_leave_the_others(folder, serial_results,
                                                                 tmp_path, capsys,
                                                                 monkeypatch):
    from hybrid_vb import smooth

    real = smooth.Estimator.run

    def run(self, seq, *a, where="sequence", **k):  # forked workers inherit the patch
        if where.endswith("s1.npz"):
            raise MemoryError("out of memory")
        if where.endswith("s3.npz"):
            os._exit(9)
        return real(self, seq, *a, where=where, **k)

    monkeypatch.setattr(smooth.Estimator, "run", run)
    out = tmp_path / "j2f"
    rc = smooth_main([str(folder), "--out", str(out), "--jobs", "2"])
    err = capsys.readouterr().err
    assert rc == 2 and "2 of 5 sequences failed" in err and "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert len(lines) == 2
    assert any("s1.npz" in ln and "MemoryError" in ln for ln in lines)
    assert any("s3.npz" in ln and "worker process died" in ln for ln in lines)
    assert sorted(p.name for p in out.iterdir()) == [f"s{i}.result.npz" for i in (0, 2, 4)]
    for i in (0, 2, 4):
        a = np.load(out / f"s{i}.result.npz", allow_pickle=False)["camera"]
        b = np.load(serial_results / f"s{i}.result.npz", allow_pickle=False)["camera"]
        assert np.array_equal(a, b)


def test_evaluate_refine_in_workers_equals_serial(folder):
    from hybrid_vb.estimator import DEFAULT_CHECKPOINT
    from hybrid_vb.evaluate import evaluate_refine

    seqs = [load_sequence(p) for p in sorted(folder.glob("*.npz"))[:3]]
    one = evaluate_refine(DEFAULT_CHECKPOINT, seqs, "rollout")
    two = evaluate_refine(DEFAULT_CHECKPOINT, seqs, "rollout", parallel.Backend(jobs=2))
    assert set(one) == set(two) and "refine-on, smoothed" in one
    for row in one:
        for k, v in one[row].items():
            if k != "ms_per_frame":
                assert v == two[row][k] or (np.isnan(v) and np.isnan(two[row][k])), (row, k)


def test_evaluate_and_calibration_clis_take_the_backend_flags(capsys):
    from hybrid_vb import calibration, evaluate

    for mod in (calibration, evaluate):
        with pytest.raises(SystemExit):
            mod.main(["--help"])
        out = capsys.readouterr().out
        assert "--jobs N" in out and "--ray ADDRESS" in out, mod.__name__


def test_ray_local_with_two_workers(folder, serial_results, tmp_path, capsys):
    import ray  # CI installs the ray extra: missing, this test fails

    t0 = time.perf_counter()
    out = tmp_path / "ray"
    # one local Ray instance for the whole test (smooth leaves a running one alone)
    parallel.ray_init("local", jobs=2)
    try:
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
        assert smooth_main([str(folder), "--out", str(out), "--ray", "local", "--jobs", "2",
                            "--quiet"]) == 0
        # Ray's workers run numpy's BLAS on one thread: sums in another order, ~1e-12
        assert _same_files(serial_results, out, tol=1e-9) == 5
        be = parallel.Backend(jobs=2, ray="local")
        got = dict(parallel.run(square, [1, "bad", 3], be, setup=int, setup_args=(1,)))
        assert got[0] == 2 and got[2] == 10 and isinstance(got[1], parallel.TaskFailure)
        got = dict(parallel.run(die_on, range(5), be))
        assert isinstance(got[3], parallel.TaskFailure) and "Ray worker died" in got[3].message
        assert all(got[i] == i for i in (0, 1, 2, 4))
        # a calibration's candidates on Ray (the model and val data through the object store)
        from hybrid_vb.calibration import candidate_metrics
        from hybrid_vb.estimator import DEFAULT_CHECKPOINT
        from hybrid_vb.model.checkpoint import load_checkpoint
        from hybrid_vb.smoother import SmootherConfig

        model, _, calib, _ = load_checkpoint(DEFAULT_CHECKPOINT)
        seqs = [load_sequence(p) for p in sorted(folder.glob("*.npz"))[:2]]
        groups = [("a", seqs[:1]), ("b", seqs[1:])]
        base = SmootherConfig.from_dict(calib["smoother"])
        trials = [base, SmootherConfig(**{**base.to_dict(), "feedback": "refined"})]
        serial = list(candidate_metrics(model, groups, trials, False, jobs=1))
        on_ray = list(candidate_metrics(model, groups, trials, False, jobs=be))
        for a, b in zip(serial, on_ray):
            for ma, mb in zip(a, b):
                for k in ("dx", "dt", "dr", "dx_rel"):
                    assert ma[k] == pytest.approx(mb[k], rel=1e-9, abs=1e-12)
    finally:
        ray.shutdown()
    # a guard against a hang (a worker that never returns), not a speed target: generous,
    # because a busy shared machine runs this test at a fraction of its quiet speed (it took
    # 180 s beside a two-worker smooth run)
    assert time.perf_counter() - t0 < 600
