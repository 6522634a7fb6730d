"""``python -m hybrid_vb.smooth SEQ.npz [more files or folders]``: the main job.

Reads ``sequence.npz`` files (FORMAT.md), runs the ViewBirdiformer network alone (refine-off)
and, with ``--refine on``, the hybrid estimator (network + sliding-window GTSAM smoother, then,
by default for a file, the whole sequence in one graph solved once: ``--estimate batch``;
``--estimate online`` keeps the sliding window's frame-t estimate), and writes one
``result.npz`` per input with both estimates and their covariances. With ground truth
in the input it prints a refine-off vs refine-on table (dx, dx_rel, dr, dt, in95, ms per
frame); with several inputs, one pooled table. ``--protocol one-step`` (the paper's protocol)
needs the ground truth of every frame; ``rollout`` (the default) never reads it.

The file's ``dt`` is honoured: the network steps 0.4 s, so a sequence at another rate (25 or
30 fps video) is estimated on the frames nearest each 0.4 s step and the result still has one
row per input frame (the others interpolated, ``keyframe`` marks which); a rate whose frames
miss the steps (0.3 s) or lie further apart than one step (1 s) is refused in one line. The
rollout feeds the file's frames one by one through the live API
(:class:`hybrid_vb.stream.OnlineEstimator`, :mod:`hybrid_vb.feed`): a file's online result is
what a stream of its frames gives.

Physically meaningless boxes (foot, or for a half-height model centre, not below the horizon;
wholly outside the image; absurd coordinates) are dropped and counted (``dropped_boxes``); a
file with nothing usable is refused (:mod:`hybrid_vb.inputs`). With several inputs every one
is validated first (each error on one line), then each sequence runs on its own: one that fails
is named in one line and the others go on; the exit status is 0 when every sequence
succeeded, else 2 (``N of M sequences failed``). Results are written atomically, so an
interrupted run leaves only complete result files, and ``--skip-existing`` skips the inputs
whose result is already there.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

import numpy as np

from . import parallel
from .cli_text import ArgumentParser, plain
from .errors import ConfigError, HybridVBError
from .estimator import (  # noqa: F401 (re-exported)
    DEFAULT_CHECKPOINT,
    ONE_STEP_CHECKPOINT,
    EstimationError,
    Estimator,
    calibrated_batch_solve,
    calibrated_window,
    centre_rule,
    checkpoint_id,
    default_checkpoint,
)
from .npzio import (
    check_distinct,
    check_writable,
    json_text,
    missing_part,
    remove_if_empty,
    write_text_atomic,
)
from .sequence import load_sequence, save_result
from .smooth_jobs import (  # noqa: F401 (re-exported)
    Job,
    expand_inputs,
    finished,
    one_line,
    output_path,
    results_table,
    validate,
)
from .smooth_report import Tally, result_warnings, warn
from .smoother_config import BATCH_SOLVES, ODOMETRY_RAMPS, ROBUST_MOTIONS


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="python -m hybrid_vb.smooth", description=plain(__doc__),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("inputs", nargs="+", type=Path, metavar="SEQ",
                   help="sequence.npz files or folders of them")
    p.add_argument("--refine", choices=("on", "off"), default="on",
                   help="on: network + smoother (default); off: the network alone")
    p.add_argument("--protocol", choices=("rollout", "one-step"), default="rollout",
                   help="rollout: online from frame 0, boxes only (default); one-step: the "
                   "state of t-1 from ground truth (needs gt_camera and gt_positions)")
    p.add_argument("--estimate", choices=("online", "smoothed", "batch"), default=None,
                   help="batch: the whole sequence in one graph solved once at the end, with "
                   "its marginals (the default with --refine on and the rollout: a file is "
                   "offline, and every frame helps pin the motion); online: frame t from the "
                   "boxes up to t (what a robot has at t, what the live API gives; the "
                   "default with --refine off or --protocol one-step); smoothed: frame t once "
                   "the window has moved past it (the boxes up to t + window; one more "
                   "marginal per frame). smoothed and batch need --refine on and the rollout. "
                   "The online estimate is written too, under online_* (with online: the "
                   "fixed-lag one under smoothed_*)")
    p.add_argument("--checkpoint", type=Path, default=None,
                   help=f"trained model (default: the shipped {DEFAULT_CHECKPOINT.name}, "
                   f"trained on its own rollouts, each prediction averaged with the mirrored "
                   f"image's; with --protocol one-step "
                   f"{ONE_STEP_CHECKPOINT.name}, trained on the true t-1 state)")
    p.add_argument("--window", type=int, default=None,
                   help="frames in the smoother's window (default: the checkpoint's, 10); "
                   "needs --refine on and the rollout")
    p.add_argument("--out", type=Path, default=None,
                   help="result file (one input) or folder (default: ./<input name>.result.npz"
                   "); a name ending in .npz is a file unless such a folder exists; missing "
                   "folders are made (and removed again when the run writes nothing there), "
                   "and each file is written whole or not at all")
    p.add_argument("--plot", type=Path, default=None, metavar="FILE.png",
                   help="trajectories over the ground truth with 2-sigma ellipses (the first "
                   "input, in input order, that has a result; a PNG)")
    p.add_argument("--animate", type=Path, default=None, metavar="FILE.gif",
                   help="the estimate frame by frame as an animated GIF (the first input that "
                   "has a result): the camera's boxes beside the bird's-eye view with 2-sigma "
                   "ellipses (python -m hybrid_vb.animate for its options)")
    p.add_argument("--json", type=Path, default=None, help="also write the metrics table here")
    p.add_argument("--skip-existing", action="store_true",
                   help="skip an input whose result file is already there and loads as a "
                   "result of the same sequence and options (resume an interrupted run)")
    p.add_argument("--odometry", choices=("on", "off"), default="on",
                   help="on: use a file's odometry readings (FORMAT.md 'odometry') as factors "
                   "(default); off: ignore them. With odometry and ground truth the table "
                   "also shows dead reckoning and the hybrid without odometry (one more run). "
                   "--protocol one-step reads no odometry (each frame starts from the true "
                   "previous pose; the table says so)")
    p.add_argument("--speed-prior", choices=("default", "on", "off"), default=None,
                   help="the absolute-motion prior (how fast people walk, factors/"
                   "speed_prior.py): default = in the batch graph only (--estimate batch; "
                   "chosen on val), on = in the online window too, off = nowhere; needs "
                   "--refine on and the rollout")
    p.add_argument("--batch-solve", choices=BATCH_SOLVES, default=None,
                   help="how --estimate batch solves its graph: gn = Gauss-Newton to its "
                   "iteration cap (the default, what the README's numbers use); best = the "
                   "same iterates, the one of lowest error kept; stop = the best iterate at "
                   "the error's first rise; guarded = as stop, then damped steps to the "
                   "optimum. On a long walk whose camera stands still gn can oscillate and "
                   "end far above its best iterate; best, stop and guarded cannot "
                   "(docs/RESULTS.md, 'The batch's Gauss-Newton on a long standing walk')")
    p.add_argument("--robust-motion", choices=ROBUST_MOTIONS, default=None,
                   help="Huber's kernel on the pedestrians' constant-velocity factors in "
                   "--estimate batch (people mostly walk straight, sometimes turn or stop): "
                   "default = the calibration's (off without odometry, on with a wheel's "
                   "full readings); on = also without them (pedestrians' error x0.94 on a "
                   "held-out draw, camera x0.97, its covariances a little wide on a dense "
                   "scene: docs/RESULTS.md, 'Huber's kernel on the batch without odometry'); "
                   "off = nowhere")
    p.add_argument("--jump-gate", choices=("on", "off"), default=None,
                   help="on: a track id whose feet jump where no walk takes them (a tracker "
                   "that hands a lost id to someone elsewhere) is estimated as a new track "
                   "from then on (hybrid_vb/id_jumps.py). Off by default: on val it brought "
                   "the pedestrians' error of ids handed on at random to x0.77 and left drawn "
                   "ids as they were, but on the held-out check its gain (x0.79) was not "
                   "clear of 1 (docs/RESULTS.md, 'A tracker that hands a lost id'). Needs the "
                   "rollout (with --refine off too: the network's tracks are split alike)")
    p.add_argument("--odometry-ramps", choices=ODOMETRY_RAMPS, default=None,
                   help="with odometry, how fast the reported covariances widen for the "
                   "readings' slow errors (a scale error, a yaw bias): fixed = the ramps "
                   "chosen on the shipped example's simulated wheel, whatever the file's "
                   "odometry_sigma; scaled = times the file's stated sigma over that wheel's "
                   "(held out: a wheel twice as noisy, positions in95 0.96 against 0.87 "
                   "fixed; one half as noisy 0.90 against 0.97; docs/RESULTS.md, 'The odometry's "
                   "ramps and the sensor's stated sigma'); "
                   "yaw = only the heading's ramp scaled, the positions' fixed (default: "
                   "fixed); needs --refine on and the rollout")
    parallel.add_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bars, no table")
    return p


def main(argv=None) -> int:
    from .errors import quiet_pipe

    quiet_pipe(argv)
    args = build_parser().parse_args(argv)
    np.seterr(all="ignore")
    format_before = warnings.formatwarning
    warnings.formatwarning = _one_line_warning  # the library's warnings, as the CLI's own
    try:
        return _main(args)
    except HybridVBError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; results already written are kept (rerun with --skip-existing to "
              "go on)", file=sys.stderr)
        return 130
    finally:
        warnings.formatwarning = format_before


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    """A warning as the command prints its own: ``warning: MESSAGE`` (no source line)."""
    return f"warning: {message}\n"


def _frame_progress(bar, last: int, batch: bool):
    """``progress(t)`` for keyframe t of a sequence's bar; with ``batch``, after the last one
    the bar says that the solve of the whole sequence runs (seconds on a long walk)."""
    def progress(t):
        bar.update(1)
        if batch and t >= last:
            bar.set_postfix_str("solving the whole sequence in one graph")
    return progress


def _run_task(est: Estimator, task):
    """One sequence on a worker: ``(result, raw seconds, refined seconds)``."""
    (seq, where, progress), (protocol, refine, estimate) = task
    return est.run(seq, protocol, refine, progress=progress, estimate=estimate, where=where)


#: the options only the rollout's smoother reads (None: not given)
SMOOTHER_OPTIONS = ("window", "speed_prior", "odometry_ramps", "batch_solve", "robust_motion")
#: what the options left out are (set on ``args`` once they are checked)
OPTION_DEFAULTS = {"speed_prior": "default", "odometry_ramps": "fixed",
                   "robust_motion": "default", "jump_gate": "off"}


def _check_options(args) -> None:
    """The options that only go together, and the defaults (set on ``args``): an option the
    run would not use is refused, not recorded in the result as if it had been used."""
    if args.estimate is None:  # offline by default where the graph runs over the sequence
        args.estimate = ("batch" if args.refine == "on" and args.protocol == "rollout"
                         else "online")
    if args.estimate != "online" and (args.refine == "off" or args.protocol == "one-step"):
        raise ConfigError(f"--estimate {args.estimate} needs --refine on and --protocol "
                          "rollout (the smoother's graph over the sequence)")
    given = [(name.replace("_", "-"), getattr(args, name)) for name in SMOOTHER_OPTIONS
             if getattr(args, name) is not None]
    if args.refine == "off" and given:
        flag, value = given[0]
        raise ConfigError(f"--{flag} {value} needs --refine on (with --refine off only the "
                          "network runs, no smoother)")
    if args.protocol == "one-step" and args.jump_gate is not None:
        given.append(("jump-gate", args.jump_gate))
    if args.protocol == "one-step" and given:
        flag, value = given[0]
        raise ConfigError(f"--{flag} {value} needs --protocol rollout (one-step refines each "
                          "frame in a graph of three, the two before it true: no window, "
                          "odometry factors, speed prior, batch or jump gate)")
    if args.batch_solve is not None and args.estimate != "batch":
        raise ConfigError(f"--batch-solve {args.batch_solve} needs --estimate batch (got "
                          f"--estimate {args.estimate})")
    if args.robust_motion is not None and args.estimate != "batch":
        raise ConfigError(f"--robust-motion {args.robust_motion} needs --estimate batch (got "
                          f"--estimate {args.estimate})")
    for name, value in OPTION_DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, value)


def _collect(args):
    """Every input validated first, every error printed (one line each), under the input rule
    the model's smoother needs (FORMAT.md, "Unusable boxes"). Returns ``(jobs to run, done,
    failed, n_inputs, n_files)``: ``done`` the ``(job, result)`` of inputs an earlier run
    finished (``--skip-existing``), ``failed`` the inputs refused."""
    empty: list[str] = []
    files = expand_inputs(args.inputs, empty)
    if empty and not files:
        raise ConfigError(empty[0] if len(empty) == 1 else "; ".join(empty))
    if (args.out is not None and len(files) > 1 and args.out.suffix == ".npz"
            and not args.out.is_dir()):
        raise ConfigError(f"--out {args.out}: several inputs need an output folder")
    _check_options(args)
    args.centre_rule = centre_rule(Path(args.checkpoint or default_checkpoint(args.protocol)),
                                   args.protocol)
    for msg in empty:
        print(f"error: {msg}", file=sys.stderr)
    failed = len(empty)
    jobs: list[Job] = []
    claimed: dict[str, Path] = {}
    for index, path in enumerate(files):
        try:
            job = validate(path, args, len(files))
            job.index = index
        except Exception as exc:  # garbage files raise all kinds; one line each
            print(f"error: {one_line(exc, path)}", file=sys.stderr)
            failed += 1
            continue
        key = os.path.abspath(job.out)
        if job.out.is_dir():  # the write would fail after the work
            print(f"error: {path}: its result {job.out} is a folder; move it away or give "
                  "another --out", file=sys.stderr)
            failed += 1
            continue
        if key in claimed:
            print(f"error: {path}: its result {job.out} would overwrite that of "
                  f"{claimed[key]} (same name); run them separately", file=sys.stderr)
            failed += 1
            continue
        claimed[key] = path
        jobs.append(job)
    done = []
    if args.skip_existing:  # a result counts as done only if the same model wrote it
        ck = Path(args.checkpoint or default_checkpoint(args.protocol))
        args.checkpoint_id = checkpoint_id(ck) if ck.is_file() else None
        args.batch_solve_default = calibrated_batch_solve(ck, args.protocol)
        args.window_default = calibrated_window(ck)
        found = [(job, finished(job, args)) for job in jobs]
        done = [(job, res) for job, res in found if res is not None]
        jobs = [job for job, res in found if res is None]
    return jobs, done, failed, len(files) + len(empty), len(files)


def _check_outputs(args, jobs: list[Job]) -> None:
    """Every place a result, the plot or the table goes, checked before the work is done."""
    where = {}
    for job in jobs:
        where.setdefault(job.out.parent, f"--out {args.out}" if args.out is not None
                         else f"{job.path}: its result {job.out}")
    if args.animate is not None and args.animate.suffix.lower() != ".gif":
        raise ConfigError(f"--animate {args.animate}: an animation is written as a GIF; give "
                          "a name ending in .gif")
    if args.plot is not None and args.plot.suffix.lower() != ".png":
        raise ConfigError(f"--plot {args.plot}: a plot is written as a PNG; give a name "
                          "ending in .png")
    for flag, kind in (("plot", "FILE.png"), ("animate", "FILE.gif"), ("json", "FILE.json")):
        path = getattr(args, flag)
        if path is not None and path.is_dir():  # found only after the work otherwise
            raise ConfigError(f"--{flag} {path}: is a folder; give a file name ({kind})")
    for flag in ("plot", "animate", "json"):
        if getattr(args, flag) is not None:
            where.setdefault(getattr(args, flag).parent, f"--{flag} {getattr(args, flag)}")
    for folder, what in where.items():
        check_writable(folder, what)
    # no result, plot or table over an input file or over another output
    check_distinct([*((f"{job.path}: its result", job.out) for job in jobs),
                    *((f"--{flag}", getattr(args, flag))
                      for flag in ("plot", "animate", "json"))],
                   [(f"the input {job.path}", job.path) for job in jobs])


def _main(args) -> int:
    jobs, done, failed, n_inputs, n_files = _collect(args)
    # the output folders this run makes (check_writable makes them before the work)
    folders = {job.out.parent for job in jobs} | {getattr(args, flag).parent for flag in (
        "plot", "animate", "json") if getattr(args, flag) is not None}
    made = [(folder, missing_part(folder)) for folder in folders]
    try:
        _check_outputs(args, jobs)
        return _run(args, jobs, done, failed, n_inputs, n_files)
    finally:  # a run that wrote nothing (refused, failed, interrupted) leaves no folder behind
        for folder, top in made:
            remove_if_empty(folder, top)


def _run(args, jobs: list[Job], done, failed: int, n_inputs: int, n_files: int) -> int:
    """The sequences run, their results written, the summary; the exit status."""
    from tqdm import tqdm

    refine = args.refine == "on"
    tally = Tally(args.protocol, refine)
    first = None  # (index, sequence, result, file name): the plot's, the first input's result
    for job, res in done:  # finished earlier: in the table, not in the timings
        try:
            seq = load_sequence(job.path)
            tally.add_terms(seq, res)
            tally.add_counts(res)
            first = _earlier(first, job, seq, res)
        except Exception as exc:
            print(f"error: {one_line(exc, job.path)}", file=sys.stderr)
            failed += 1
    if done and not args.quiet:
        print(f"skipped {len(done)} input{'s' if len(done) > 1 else ''} whose result is "
              "already there (--skip-existing)", file=sys.stderr)
    # each sequence on its own (here, in worker processes or on Ray): a failure is named in
    # one line and the others go on; each result is written as soon as it comes back
    backend = parallel.from_args(args)
    serial = backend.serial
    bars: dict[int, object] = {}
    pending: dict[int, object] = {}  # the sequences handed out, until their result is back

    def tasks():
        nonlocal failed
        for i, job in enumerate(jobs):
            if job.rate_note and not args.quiet:
                print(job.rate_note, file=sys.stderr)
            if job.pitch_note:
                bar.write(job.pitch_note, file=sys.stderr)
            if job.no_boxes:
                bar.write(f"{job.path.name}: not one pedestrian box in any frame; nothing for "
                          "the smoother to refine against (the camera is the network's guess "
                          "alone)", file=sys.stderr)
            try:
                seq = load_sequence(job.path)
            except Exception as exc:  # changed or removed since it was validated
                bar.write(f"error: {one_line(exc, job.path)}", file=sys.stderr)
                failed += 1
                bar.update(1)
                continue
            progress = None
            if serial:  # the frames of the sequence running here
                bars[i] = tqdm(total=job.n_key - 1, desc=job.path.name, unit="frame",
                               leave=False, disable=args.quiet or None, file=sys.stderr)
                progress = _frame_progress(bars[i], job.n_key - 1,
                                           refine and args.estimate == "batch")
            pending[i] = seq
            yield i, (seq, str(job.path), progress)

    opts = (args.protocol, refine, args.estimate)
    if jobs and not serial and not args.quiet:  # before the bar, not glued to its line
        print(f"{len(jobs)} sequence{'s' if len(jobs) > 1 else ''} on {backend.describe()}",
              file=sys.stderr)
    bar = tqdm(total=len(jobs), desc="sequences", unit="seq",
               disable=args.quiet or len(jobs) < 2 or None, file=sys.stderr)
    # no terminal (a log file, nohup, a cluster job): tqdm is off, so one line per result
    lines = not args.quiet and len(jobs) > 1 and bool(bar.disable)
    n_back = 0
    # one engine, built (and its checkpoint and options checked) here; workers get it as it
    # is (forked, or through Ray's object store: the nodes need no checkpoint file)
    est = (Estimator(args.checkpoint or default_checkpoint(args.protocol), args.window,
                     odometry=args.odometry == "on", compare_odometry=refine,
                     speed_prior=args.speed_prior, batch_solve=args.batch_solve,
                     robust_motion=args.robust_motion, odometry_ramps=args.odometry_ramps,
                     jump_gate=args.jump_gate == "on")
           if jobs else None)
    order: list[int] = []  # task number -> job index (load failures take no task)

    def numbered():
        for i, t in tasks():
            order.append(i)
            yield t, opts

    for k, value in parallel.run(_run_task, numbered(), backend, setup=parallel.given,
                                 setup_args=(est,)):
        i = order[k]
        seq = pending.pop(i)
        if i in bars:
            bars.pop(i).close()
        bar.update(1)
        job = jobs[i]
        n_back += 1
        if lines:
            print(f"[{n_back}/{len(jobs)}] {job.path.name}", file=sys.stderr, flush=True)
        try:
            if isinstance(value, parallel.TaskFailure):
                raise HybridVBError(value.message)
            res, t_raw, t_ref = value
            out = save_result(res, job.out)
            tally.add_terms(seq, res)
        except Exception as exc:  # KeyboardInterrupt is no Exception: it ends the run
            bar.write(f"error: {one_line(exc, job.path)}", file=sys.stderr)
            failed += 1
            continue
        tally.add_run(res, job.n_key, t_raw, t_ref)
        warn(result_warnings(job.path.name, res), bar.write)
        n_dropped = int(res.extras["dropped_boxes"].sum())
        if n_dropped and not args.quiet:
            bar.write(f"{job.path.name}: {job.dropped or f'{n_dropped} unusable boxes dropped'} "
                      "(dropped_boxes in the result)", file=sys.stderr)
        first = _earlier(first, job, seq, res)
        if not args.quiet and n_files == 1:
            print(f"wrote {out}")
    bar.close()
    return _finish(args, tally, est, first, failed, n_inputs, n_files)


def _earlier(first, job: Job, seq, res):
    """The plot's input: ``first`` (``(index, sequence, result, name)`` or None) or ``job``
    with its ``seq`` and ``res``, whichever comes first among the inputs (not the first
    result back: with --jobs the order the results come in is the workers')."""
    if first is not None and first[0] < job.index:
        return first
    return job.index, seq, res, job.path.stem


def _finish(args, tally: Tally, est, first, failed: int, n_inputs: int, n_files: int) -> int:
    """After the run: the summary, the table as JSON, the plot and animation of the first
    input with a result (written now or by an earlier run); the exit status (2 when any
    input failed)."""
    if n_files > 1 and not args.quiet:
        print(f"wrote {tally.written} result file{'' if tally.written == 1 else 's'} to "
              f"{args.out or Path.cwd()}")
    rows = tally.rows()
    if not args.quiet:
        tally.print_summary(rows, args.estimate, first is not None)
    if tally.written and not est.calibrated and tally.refine:  # said even with --quiet
        print(f"warning: {est.uncalibrated_note}", file=sys.stderr)
    if args.json is not None:
        write_text_atomic(args.json, json_text(rows, indent=2))
    if first is None:  # every sequence failed (each said why)
        for flag in ("plot", "animate"):
            if getattr(args, flag) is not None:
                print(f"--{flag} {getattr(args, flag)}: not written, no sequence has a result",
                      file=sys.stderr)
    else:
        _, seq, res, name = first
    if args.plot is not None and first is not None:
        from .plots import plot_result

        try:
            plot_result(seq, res, args.plot, name=name)
        except Exception as exc:  # the results are written; the plot alone is lost
            print(f"error: --plot {one_line(exc, args.plot)}", file=sys.stderr)
            return 2
        if not args.quiet:
            print(f"plot: {args.plot}")
    if args.animate is not None and first is not None:
        from .animate import animate_result, describe

        try:
            _, n, ms, every = animate_result(seq, res, args.animate, name=name,
                                             progress=not args.quiet)
        except Exception as exc:  # the results are written; the animation alone is lost
            print(f"error: --animate {one_line(exc, args.animate)}", file=sys.stderr)
            return 2
        if not args.quiet:
            print(f"animation: {args.animate} ({n} frames, {describe(ms, every)})")
    if failed and n_inputs > 1:
        print(f"{failed} of {n_inputs} sequences failed", file=sys.stderr)
    return 2 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
