"""Where independent tasks run: in this process, in local worker processes (``--jobs N``), or
on a Ray cluster (``--ray ADDRESS``).

One backend for every command that runs many independent pieces of work: ``smooth FOLDER``
(one task per sequence), ``evaluate`` (one per test sequence) and ``calibration`` (one per
candidate setting and val camera). Each worker builds its state once (``setup(*setup_args)``,
e.g. a checkpoint's :class:`~hybrid_vb.estimator.Estimator`) and then runs ``fn(state, task)``
on the tasks it is handed. Results travel back to the caller, who writes the files, so a Ray
cluster needs no shared file system (the nodes need ``hybrid_vb`` installed, nothing else).

Failures stay with their task: a task that raises comes back as a :class:`TaskFailure` (one
line) and the others go on; a worker process that dies (killed, out of memory, a crash inside
a native library) is replaced, and the tasks it took with it are tried again; only the task
that kills its worker again is reported failed.

The numbers are the same whatever the backend: every worker runs one torch thread, as the
serial path does (:class:`~hybrid_vb.estimator.Estimator` sets it), and no task depends on
another's state.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from .errors import ConfigError

#: how many times a task whose Ray worker died is handed out before it is reported failed
ATTEMPTS = 2


@dataclass(frozen=True)
class Backend:
    """``jobs``: worker processes (1: this process), or with ``ray`` the number of Ray workers
    (1: one per CPU the cluster offers); ``ray``: a Ray address (``auto``: the running
    cluster; ``local``: start one on this machine and stop it afterwards; ``HOST:PORT`` or
    ``ray://HOST:PORT``), None for local processes."""

    jobs: int = 1
    ray: str | None = None

    def __post_init__(self):
        if not isinstance(self.jobs, int) or self.jobs < 1:
            raise ConfigError(f"--jobs must be a positive integer, got {self.jobs!r}")
        if self.ray is not None and not str(self.ray).strip():
            raise ConfigError("--ray needs an address: auto, local, HOST:PORT or "
                              "ray://HOST:PORT")

    @property
    def serial(self) -> bool:
        return self.ray is None and self.jobs == 1

    def check(self) -> None:
        """What can be checked of ``--ray`` without starting the work, as a one-line
        :class:`ConfigError`: Ray is installed and a ``HOST:PORT`` (``ray://HOST:PORT``)
        address is well formed and accepts a connection. ``auto`` (the running cluster) and
        ``local`` (started here) are left to the first run: only ``ray.init`` can tell, and it
        starts or joins a cluster, which is not cheap."""
        if self.ray is None:
            return
        _import_ray()
        if self.ray not in ("auto", "local"):
            _check_reachable(self.ray)

    def describe(self) -> str:
        if self.ray is not None:
            n = f"{self.jobs} workers" if self.jobs > 1 else "one worker per CPU"
            return f"Ray ({self.ray}, {n})"
        return "serial" if self.jobs == 1 else f"{self.jobs} worker processes"


def as_backend(b: Backend | int | None) -> Backend:
    """A :class:`Backend` from a backend, a number of jobs (the older ``jobs=`` arguments) or
    None (serial)."""
    if isinstance(b, Backend):
        return b
    return Backend(jobs=max(1, int(b or 1)))


def add_arguments(p, what: str = "sequences") -> None:
    """``--jobs N`` and ``--ray ADDRESS`` on an argparse parser."""
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help=f"worker processes for the {what} (default 1: this process); each "
                   "runs one torch thread, results are identical to the serial run. With "
                   "--ray: the number of Ray workers (default: one per CPU of the cluster)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the tasks on Ray: auto (the running cluster), local (start one "
                   "on this machine), HOST:PORT or ray://HOST:PORT; needs the ray extra "
                   "(pip install -e '.[ray]') on every node")


def from_args(a, check: bool = False) -> Backend:
    """The backend of parsed ``--jobs`` / ``--ray`` arguments (:class:`ConfigError` if bad;
    with ``check`` also :meth:`Backend.check`, for a command that works long before its first
    task is handed out)."""
    backend = Backend(jobs=a.jobs, ray=a.ray)
    if check:
        backend.check()
    return backend


@dataclass(frozen=True)
class TaskFailure:
    """A task that raised (or whose worker died): ``message`` is one line."""

    message: str


def given(obj):
    """A setup that hands every worker ``obj`` as built by the caller (forked workers inherit
    it, Ray workers get one copy through the object store)."""
    return obj


def _one_line(exc: BaseException) -> str:
    from .errors import HybridVBError

    text = " ".join(str(exc).split()) or type(exc).__name__
    if not isinstance(exc, HybridVBError):
        text = f"{type(exc).__name__}: {text}"
    return text if len(text) <= 300 else text[:297] + "..."


def _call(fn, state, task):
    try:
        return fn(state, task)
    except Exception as exc:  # the task's own failure; KeyboardInterrupt ends the run
        return TaskFailure(_one_line(exc))


def _one_thread():
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def run(fn: Callable[[Any, Any], Any], tasks: Iterable, backend: Backend | int | None = None,
        setup: Callable | None = None, setup_args: tuple = (), ordered: bool = False
        ) -> Iterator[tuple[int, Any]]:
    """Run ``fn(state, task)`` on every task; yield ``(index, value)`` as each finishes (in
    task order with ``ordered``), ``value`` a :class:`TaskFailure` when the task failed.

    ``state`` is ``setup(*setup_args)``, built once per worker (None without ``setup``).
    ``tasks`` is consumed lazily: at most twice as many tasks as workers are in flight, so a
    corpus of thousands of sequences is never in memory at once. ``fn`` and ``setup`` must be
    module-level functions for worker processes and Ray (they are pickled by name); the
    serial backend also takes closures (e.g. a progress bar inside a task)."""
    backend = as_backend(backend)
    if backend.serial:
        gen = _serial(fn, tasks, setup, setup_args)
    elif backend.ray is not None:
        gen = _ray(fn, tasks, backend, setup, setup_args)
    else:
        gen = _processes(fn, tasks, backend.jobs, setup, setup_args)
    if not ordered:
        yield from gen
        return
    buf, nxt = {}, 0
    for i, v in gen:
        buf[i] = v
        while nxt in buf:
            yield nxt, buf.pop(nxt)
            nxt += 1


def _serial(fn, tasks, setup, setup_args):
    state = None
    failure = None
    if setup is not None:
        try:
            state = setup(*setup_args)
        except Exception as exc:
            failure = TaskFailure(_one_line(exc))
    for i, task in enumerate(tasks):
        yield i, failure if failure is not None else _call(fn, state, task)


# ---- local worker processes ---------------------------------------------------------------

_WORKER: dict = {}  # a worker process's own state


def _init_worker(setup, setup_args):
    import signal

    # Ctrl-C reaches the whole process group: the caller stops the workers (terminate), a
    # worker that stopped itself would break the pool under the caller mid-shutdown
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _one_thread()
    _WORKER.clear()
    try:
        _WORKER["state"] = setup(*setup_args) if setup is not None else None
    except Exception as exc:  # every task of this worker reports it
        _WORKER["failure"] = TaskFailure(_one_line(exc))


def _worker_call(fn, task):
    if "failure" in _WORKER:
        return _WORKER["failure"]
    return _call(fn, _WORKER.get("state"), task)


@contextmanager
def _held_interrupt():
    """Ctrl-C held until the block is done, then raised: CPython drops a KeyboardInterrupt
    raised in fork's after-fork callbacks ('Exception ignored in: _releaseLock'), and a
    Ctrl-C that came while the workers were forked was lost (the run went on to the end).
    Outside the main thread (no signal handler can be set there) the block runs as it is."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
    if got and callable(old):
        old(signal.SIGINT, None)  # Python's own handler raises KeyboardInterrupt
    elif got and old == signal.SIG_DFL:
        os.kill(os.getpid(), signal.SIGINT)


#: the same, for the callers outside this module (train: a checkpoint written and the step it
#: says it kept)
held_interrupt = _held_interrupt


def _mp_context():
    import multiprocessing

    # fork: workers start at once and inherit the setup arguments without pickling them
    # (a model, rendered val data); spawn where fork is not offered (macOS, Windows)
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


def _processes(fn, tasks, jobs, setup, setup_args):
    """Tasks over ``jobs`` worker processes. A worker that dies breaks the whole pool and
    every task in flight with it: those are rerun one at a time in a fresh pool, so that only
    the task that kills its worker when it runs alone is reported failed."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    source = iter(enumerate(tasks))
    suspects: list[tuple[int, Any]] = []  # in flight when a worker died
    exhausted = False
    while suspects or not exhausted:
        ex = ProcessPoolExecutor(jobs, mp_context=_mp_context(), initializer=_init_worker,
                                 initargs=(setup, setup_args))
        inflight: dict = {}  # future -> (index, task, ran alone)
        broken = False
        try:
            while True:
                while not broken and len(inflight) < 2 * jobs:
                    if suspects:
                        if inflight:  # a suspect runs alone
                            break
                        (i, task), alone = suspects.pop(0), True
                    else:
                        nxt = next(source, None)
                        if nxt is None:
                            exhausted = True
                            break
                        (i, task), alone = nxt, False
                    try:
                        with _held_interrupt():  # the first submit forks the workers
                            inflight[ex.submit(_worker_call, fn, task)] = (i, task, alone)
                    except BrokenProcessPool:
                        suspects.insert(0, (i, task))
                        broken = True
                    if alone:
                        break
                if not inflight:
                    break
                done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                for f in done:
                    i, task, alone = inflight.pop(f)
                    try:
                        value = f.result()
                    except BrokenProcessPool:
                        broken = True
                        if not alone:
                            suspects.append((i, task))
                            continue
                        value = TaskFailure("its worker process died (killed, out of memory, "
                                            "or a crash in a native library)")
                    yield i, value
                if broken and not inflight:
                    break
        except BaseException:  # Ctrl-C, or the caller stopped reading: stop the work in flight
            _terminate_workers(ex)
            raise
        finally:
            ex.shutdown(wait=not broken, cancel_futures=True)


def _terminate_workers(ex) -> None:
    """Stop ``ex``'s worker processes now. ``shutdown(cancel_futures=True)`` cancels only the
    tasks not yet handed to a worker; without this, a Ctrl-C waited for the tasks already
    running and queued (a whole sequence each, tens of seconds) whose results nobody reads.
    The executor has no public call for it before Python 3.14 (``terminate_workers``).

    The executor's threads may still write to the pipes of the stopped workers: SIGPIPE is
    ignored from here on (those writes fail quietly), else a CLI's ``quiet_pipe`` (SIGPIPE's
    default action, meant for a reader of stdout that went away) killed the process before
    or after its last line."""
    import signal
    import threading

    if hasattr(signal, "SIGPIPE") and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)
    stop = getattr(ex, "terminate_workers", None)
    if stop is not None:
        stop()
        return
    for p in list((getattr(ex, "_processes", None) or {}).values()):
        p.terminate()


# ---- Ray ----------------------------------------------------------------------------------

def _import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError("--ray needs Ray: pip install -e '.[ray]' (on every node of the "
                          "cluster)") from None
    return ray


class _RayWorker:
    """A Ray actor holding one worker's state."""

    def __init__(self, setup, *setup_args):
        _init_worker(setup, setup_args)

    def call(self, fn, task):
        return _worker_call(fn, task)


def ray_init(address: str, jobs: int = 1):
    """Connect to (``auto``, ``HOST:PORT``, ``ray://...``) or start (``local``) a Ray cluster
    unless this process is connected already. Returns True when this call connected (the
    caller then shuts it down), False when a connection existed."""
    ray = _import_ray()
    if ray.is_initialized():
        return False
    if address not in ("auto", "local"):
        _check_reachable(address)
    kw = dict(include_dashboard=False, log_to_driver=False, logging_level="ERROR",
              runtime_env={"env_vars": {"OMP_NUM_THREADS": "1"}})
    try:
        if address == "local":  # a new instance, even where a cluster runs already
            ray.init(address="local", num_cpus=jobs if jobs > 1 else None,
                     object_store_memory=512 * 1024 ** 2, **kw)
        else:
            ray.init(address=address, **kw)
    except Exception as exc:
        raise ConfigError(f"--ray {address}: cannot start or reach a Ray cluster: "
                          f"{_one_line(exc)}") from None
    return True


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """A one-line :class:`ConfigError` unless ``HOST:PORT`` (or ``ray://HOST:PORT``) accepts a
    TCP connection within ``timeout`` seconds (Ray itself would retry for minutes)."""
    import socket

    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ConfigError(f"--ray {address}: expected auto, local, HOST:PORT or "
                          "ray://HOST:PORT")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise ConfigError(f"--ray {address}: cannot reach {host}:{port} "
                          f"({exc.strerror or type(exc).__name__})") from None


def _ray(fn, tasks, backend, setup, setup_args):
    ray = _import_ray()
    started = ray_init(backend.ray, backend.jobs)
    actors = []
    try:
        n = backend.jobs if backend.jobs > 1 else max(
            1, int(ray.cluster_resources().get("CPU", 1)))
        Actor = ray.remote(num_cpus=1, max_restarts=0)(_RayWorker)
        refs = [ray.put(a) for a in setup_args]  # one copy in the object store, not per actor

        def new_actor():
            a = Actor.remote(setup, *refs)
            actors.append(a)
            return a

        idle = [new_actor() for _ in range(n)]
        source = iter(enumerate(tasks))
        retry: list[tuple[int, Any]] = []
        tries: dict[int, int] = {}
        inflight: dict = {}  # ObjectRef -> (index, task, actor)
        exhausted = False
        while True:
            while idle and (retry or not exhausted):
                if retry:
                    i, task = retry.pop(0)
                else:
                    nxt = next(source, None)
                    if nxt is None:
                        exhausted = True
                        break
                    i, task = nxt
                a = idle.pop()
                inflight[a.call.remote(fn, task)] = (i, task, a)
            if not inflight:
                break
            done, _ = ray.wait(list(inflight), num_returns=1)
            for ref in done:
                i, task, a = inflight.pop(ref)
                try:
                    value = ray.get(ref)
                except ray.exceptions.RayActorError:  # the worker died: a fresh one
                    ray.kill(a)
                    idle.append(new_actor())
                    tries[i] = tries.get(i, 0) + 1
                    if tries[i] >= ATTEMPTS:
                        yield i, TaskFailure("its Ray worker died (killed, out of memory, or a "
                                             "crash in a native library)")
                    else:
                        retry.append((i, task))
                    continue
                except ray.exceptions.RayError as exc:
                    value = TaskFailure(_one_line(exc))
                idle.append(a)
                yield i, value
    finally:
        for a in actors:
            try:
                ray.kill(a)
            except Exception:  # already gone
                pass
        if started:
            ray.shutdown()


def cpu_count() -> int:
    """CPUs this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1
