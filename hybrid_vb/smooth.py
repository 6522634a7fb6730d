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

Physically meaningless boxes (foot, or for a half-height model centre, not below the horizon,
wholly outside the image,
absurd coordinates) are dropped and counted (``dropped_boxes``); a file with nothing usable is
refused (:mod:`hybrid_vb.inputs`). With several inputs every one is validated first (each error
on one line), then each sequence runs on its own: one that fails is named in one line and the
others go on; the exit status is 0 when every sequence succeeded, else 2 (``N of M sequences
failed``). Results are written atomically, so an interrupted run leaves only complete result
files, and ``--skip-existing`` skips the inputs whose result is already there.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from . import parallel
from .errors import ConfigError, HybridVBError
from .estimator import (  # noqa: F401 (re-exported)
    DEFAULT_CHECKPOINT,
    ONE_STEP_CHECKPOINT,
    EstimationError,
    Estimator,
    calibrated_batch_solve,
    centre_rule,
    checkpoint_id,
    default_checkpoint,
)
from .npzio import check_writable, write_text_atomic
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
from .smoother_config import BATCH_SOLVES, ODOMETRY_RAMPS, ROBUST_MOTIONS


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hybrid_vb.smooth", description=__doc__,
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
                   help="frames in the smoother's window (default: the checkpoint's, 10)")
    p.add_argument("--out", type=Path, default=None,
                   help="result file (one input) or folder (default: ./<input name>.result.npz)")
    p.add_argument("--plot", type=Path, default=None, metavar="FILE.png",
                   help="trajectories over the ground truth with 2-sigma ellipses (first input)")
    p.add_argument("--json", type=Path, default=None, help="also write the metrics table here")
    p.add_argument("--skip-existing", action="store_true",
                   help="skip an input whose result file is already there and loads as a "
                   "result of the same sequence and options (resume an interrupted run)")
    p.add_argument("--odometry", choices=("on", "off"), default="on",
                   help="on: use a file's odometry readings (FORMAT.md 'odometry') as factors "
                   "(default); off: ignore them. With odometry and ground truth the table "
                   "also shows dead reckoning and the hybrid without odometry (one more run)")
    p.add_argument("--speed-prior", choices=("default", "on", "off"), default="default",
                   help="the absolute-motion prior (how fast people walk, factors/"
                   "speed_prior.py): default = in the batch graph only (--estimate batch; "
                   "chosen on val), on = in the online window too, off = nowhere")
    p.add_argument("--batch-solve", choices=BATCH_SOLVES, default=None,
                   help="how --estimate batch solves its graph: gn = Gauss-Newton to its "
                   "iteration cap (the default, what the README's numbers use); best = the "
                   "same iterates, the one of lowest error kept; stop = the best iterate at "
                   "the error's first rise; guarded = as stop, then damped steps to the "
                   "optimum. On a long walk whose camera stands still gn can oscillate and "
                   "end far above its best iterate; best, stop and guarded cannot "
                   "(docs/RESULTS.md, 'The batch's Gauss-Newton on a long standing walk')")
    p.add_argument("--robust-motion", choices=ROBUST_MOTIONS, default="default",
                   help="Huber's kernel on the pedestrians' constant-velocity factors in "
                   "--estimate batch (people mostly walk straight, sometimes turn or stop): "
                   "default = the calibration's (off without odometry, on with a wheel's "
                   "full readings); on = also without them (pedestrians' error x0.94 on a "
                   "held-out draw, camera x0.97, its covariances a little wide on a dense "
                   "scene: docs/RESULTS.md, session 21); off = nowhere")
    p.add_argument("--odometry-ramps", choices=ODOMETRY_RAMPS, default="fixed",
                   help="with odometry, how fast the reported covariances widen for the "
                   "readings' slow errors (a scale error, a yaw bias): fixed = the ramps "
                   "chosen on the shipped example's simulated wheel, whatever the file's "
                   "odometry_sigma; scaled = times the file's stated sigma over that wheel's "
                   "(held out: a wheel twice as noisy, positions in95 0.96 against 0.87 "
                   "fixed; one half as noisy 0.90 against 0.97; docs/RESULTS.md, session 22); "
                   "yaw = only the heading's ramp scaled, the positions' fixed")
    parallel.add_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bars, no table")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    np.seterr(all="ignore")
    try:
        return _main(args)
    except HybridVBError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; results already written are kept (rerun with --skip-existing to "
              "go on)", file=sys.stderr)
        return 130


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


def _main(args) -> int:
    from tqdm import tqdm

    from .metrics import error_terms, summarize

    empty: list[str] = []
    files = expand_inputs(args.inputs, empty)
    if empty and not files:
        raise ConfigError(empty[0] if len(empty) == 1 else "; ".join(empty))
    if args.out is not None and len(files) > 1 and args.out.suffix == ".npz":
        raise ConfigError(f"--out {args.out}: several inputs need an output folder")
    if args.estimate is None:  # offline by default where the graph runs over the sequence
        args.estimate = ("batch" if args.refine == "on" and args.protocol == "rollout"
                         else "online")
    if args.estimate != "online" and (args.refine == "off" or args.protocol == "one-step"):
        raise ConfigError(f"--estimate {args.estimate} needs --refine on and --protocol "
                          "rollout (the smoother's graph over the sequence)")
    if args.batch_solve is not None and args.estimate != "batch":
        raise ConfigError(f"--batch-solve {args.batch_solve} needs --estimate batch (got "
                          f"--estimate {args.estimate})")
    if args.robust_motion != "default" and args.estimate != "batch":
        raise ConfigError(f"--robust-motion {args.robust_motion} needs --estimate batch (got "
                          f"--estimate {args.estimate})")
    # 1. every input validated first, every error listed (one line each), under the input
    # rule the model's smoother needs (FORMAT.md, "Unusable boxes")
    args.centre_rule = centre_rule(Path(args.checkpoint or default_checkpoint(args.protocol)),
                                   args.protocol)
    jobs: list[Job] = []
    for msg in empty:
        print(f"error: {msg}", file=sys.stderr)
    failed = len(empty)
    n_inputs = len(files) + len(empty)
    claimed: dict[str, Path] = {}
    for path in files:
        try:
            job = validate(path, args, len(files))
        except Exception as exc:  # garbage files raise all kinds; one line each
            print(f"error: {one_line(exc, path)}", file=sys.stderr)
            failed += 1
            continue
        key = os.path.abspath(job.out)
        if key in claimed:
            print(f"error: {path}: its result {job.out} would overwrite that of "
                  f"{claimed[key]} (same name); run them separately", file=sys.stderr)
            failed += 1
            continue
        claimed[key] = path
        jobs.append(job)
    done = []  # (job, result) of the inputs finished by an earlier run
    if args.skip_existing:  # a result counts as done only if the same model wrote it
        ck = Path(args.checkpoint or default_checkpoint(args.protocol))
        args.checkpoint_id = checkpoint_id(ck) if ck.is_file() else None
        args.batch_solve_default = calibrated_batch_solve(ck, args.protocol)
        found = [(job, finished(job, args)) for job in jobs]
        done = [(job, res) for job, res in found if res is not None]
        jobs = [job for job, res in found if res is None]
    # every place a result, the plot or the table goes, checked before the work is done
    where = {}
    for job in jobs:
        where.setdefault(job.out.parent, f"--out {args.out}" if args.out is not None
                         else f"{job.path}: its result {job.out}")
    for flag in ("plot", "json"):
        if getattr(args, flag) is not None:
            where.setdefault(getattr(args, flag).parent, f"--{flag} {getattr(args, flag)}")
    for folder, what in where.items():
        check_writable(folder, what)
    refine = args.refine == "on"
    terms = {"refine-off": [], "odometry alone": [], "refine-on, no odometry": [],
             "refine-on": []}
    times = {"refine-off": [0.0, 0], "refine-on": [0.0, 0]}
    failed_frames = total_frames = dropped_total = written = 0
    first = None

    def add_terms(seq, res):
        if not seq.has_ground_truth:
            return
        off = error_terms(seq, res.raw_camera, res.raw_positions, args.protocol,
                          res.extras.get("raw_positions_cov"))
        on = (error_terms(seq, res.camera, res.positions, args.protocol, res.positions_cov)
              if refine else None)
        terms["refine-off"].append(off)
        if on is not None:
            terms["refine-on"].append(on)
        ex = res.extras
        if "odometry_camera" in ex and np.isfinite(ex["odometry_camera"]).all():
            terms["odometry alone"].append(error_terms(seq, ex["odometry_camera"],
                                                       ex["odometry_positions"], args.protocol))
        if "no_odometry_camera" in ex:
            terms["refine-on, no odometry"].append(error_terms(
                seq, ex["no_odometry_camera"], ex["no_odometry_positions"], args.protocol,
                ex["no_odometry_positions_cov"]))

    for job, res in done:  # finished earlier: in the table, not in the timings
        try:
            add_terms(load_sequence(job.path), res)
        except Exception as exc:
            print(f"error: {one_line(exc, job.path)}", file=sys.stderr)
            failed += 1
    if done and not args.quiet:
        print(f"skipped {len(done)} input{'s' if len(done) > 1 else ''} whose result is "
              "already there (--skip-existing)", file=sys.stderr)
    # 2. each sequence on its own (here, in worker processes or on Ray): a failure is named
    # in one line and the others go on; each result is written as soon as it comes back
    backend = parallel.from_args(args)
    serial = backend.serial
    bars: dict[int, object] = {}

    pending: dict[int, object] = {}  # the sequences handed out, until their result is back

    def tasks():
        nonlocal failed
        for i, job in enumerate(jobs):
            if job.rate_note and not args.quiet:
                print(job.rate_note, file=sys.stderr)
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
    bar = tqdm(total=len(jobs), desc="sequences", unit="seq",
               disable=args.quiet or len(jobs) < 2 or None, file=sys.stderr)
    if jobs and not serial and not args.quiet:
        print(f"{len(jobs)} sequence{'s' if len(jobs) > 1 else ''} on {backend.describe()}",
              file=sys.stderr)
    # one engine, built (and its checkpoint and options checked) here; workers get it as it
    # is (forked, or through Ray's object store: the nodes need no checkpoint file)
    est = (Estimator(args.checkpoint or default_checkpoint(args.protocol), args.window,
                     odometry=args.odometry == "on", compare_odometry=refine,
                     speed_prior=args.speed_prior, batch_solve=args.batch_solve,
                     robust_motion=args.robust_motion, odometry_ramps=args.odometry_ramps)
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
        path = job.path
        try:
            if isinstance(value, parallel.TaskFailure):
                raise HybridVBError(value.message)
            res, t_raw, t_ref = value
            out = save_result(res, job.out)
            key = res.extras["keyframe"]
            n_failed = int(res.extras["refine_failed"][key].sum()) if refine else 0
            n_dropped = int(res.extras["dropped_boxes"].sum())
            add_terms(seq, res)
        except Exception as exc:  # KeyboardInterrupt is no Exception: it ends the run
            bar.write(f"error: {one_line(exc, path)}", file=sys.stderr)
            failed += 1
            continue
        written += 1
        total_frames += job.n_key
        failed_frames += n_failed
        dropped_total += n_dropped
        if bool(res.extras.get("batch_failed", False)):
            bar.write(f"{path.name}: the batch solve was not made (a frame without a network "
                      "prediction, or the solve failed); the online estimate is written "
                      "(batch_failed)", file=sys.stderr)
        last = float(res.extras.get("batch_unsettled", np.nan))
        if np.isfinite(last):
            bar.write(f"{path.name}: the batch's Gauss-Newton did not settle (its last step "
                      f"at the iteration cap moved a value by {last:.2g} m or rad); compare "
                      "--batch-solve best or guarded, which solve it otherwise "
                      "(batch_unsettled)", file=sys.stderr)
        if n_dropped and not args.quiet:
            bar.write(f"{path.name}: {job.dropped or f'{n_dropped} unusable boxes dropped'} "
                      "(dropped_boxes in the result)", file=sys.stderr)
        for name, secs in (("refine-off", t_raw), ("refine-on", t_raw + t_ref)):
            times[name][0] += secs
            times[name][1] += job.n_key
        if first is None:
            first = (seq, res)
        if not args.quiet and len(files) == 1:
            print(f"wrote {out}")
    bar.close()
    if files and not args.quiet and len(files) > 1:
        dest = args.out or Path.cwd()
        print(f"wrote {written} result files to {dest}")
    rows = {}
    for name in terms:
        if terms[name]:
            m = summarize(terms[name])
            t = times.get(name, (0.0, 0))
            m["ms_per_frame"] = 1e3 * t[0] / t[1] if t[1] else float("nan")
            rows[name] = m
    if rows and not args.quiet:
        n = len(terms["refine-off"])
        print(f"\n{args.protocol} protocol, {n} sequence{'s' if n > 1 else ''} with ground "
              f"truth{' (pooled)' if n > 1 else ''}:")
        print(results_table(rows))
        if args.estimate == "smoothed":
            print("refine-on: the fixed-lag smoothed estimate (each frame once the window has "
                  "moved past it)")
        elif args.estimate == "batch":
            print("refine-on: the batch estimate (the whole sequence in one graph)")
    elif first is not None and not args.quiet:
        print("no ground truth in the input: no accuracy printed")
    if refine and not args.quiet and total_frames:
        print(f"refinement fell back to the network on {failed_frames} of {total_frames} "
              "frames")
    if dropped_total and not args.quiet:
        print(f"dropped {dropped_total} unusable box{'es' if dropped_total > 1 else ''} "
              "(FORMAT.md, unusable boxes)")
    if written and not est.calibrated and refine and not args.quiet:
        print(f"note: {est.path} carries no smoother calibration; "
              "default noise used", file=sys.stderr)
    if args.json is not None:
        write_text_atomic(args.json, json.dumps(rows, indent=2, default=float))
    if args.plot is not None and first is not None:
        from .plots import plot_result

        try:
            plot_result(first[0], first[1], args.plot)
        except Exception as exc:  # the results are written; the plot alone is lost
            print(f"error: {one_line(exc, args.plot)}", file=sys.stderr)
            return 2
        if not args.quiet:
            print(f"plot: {args.plot}")
    if failed and n_inputs > 1:
        print(f"{failed} of {n_inputs} sequences failed", file=sys.stderr)
    return 2 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
