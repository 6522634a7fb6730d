"""``python -m hybrid_vb.bench``: latency, throughput and memory of the estimator on one core.

- per-frame latency (median and p95) of the network step, the smoother update (new factors,
  Gauss-Newton, freezing, marginalisation) and the covariance extraction, for N visible
  pedestrians in {5, 15, 30, 60} and windows {5, 10, 20};
- batched one-step network throughput (frames per second);
- memory on a 1,000-frame, 80-pedestrian sequence: resident set size sampled along the run
  (bounded by the window, not the sequence length) and its peak;
- the streaming API (:class:`hybrid_vb.stream.OnlineEstimator`, refine on): latency of one
  ``update`` (median and p95) for N visible pedestrians in {5, 15, 30}, on a keyframe (a
  network step: network + smoother + covariances + bookkeeping) and between keyframes (a
  25 fps frame that is only propagated), and the memory of a 10,000-frame stream (RSS growth
  from frame 1,000 to the end: bounded, nothing grows with the stream);
- ``--only-inputs``: levelling a pitched or rolled camera's boxes and undistorting a lens's,
  ms per frame of N boxes (:mod:`hybrid_vb.bench_inputs`);
- ``--only-scaleout``: ``smooth FOLDER`` serially, with ``--jobs 2`` and on Ray, sequences per
  second side by side (:mod:`hybrid_vb.bench_scaleout`).

The crowd is synthetic (N pedestrians kept in view of a camera walking through them), the
network and the smoother are the real ones. A row on which the refine failed on some frames
(the smoother fell back to the network: a damaged or diverged checkpoint) says so in its last
cell and under its table, and is warned about; so is a checkpoint without a smoother
calibration, as smooth warns. Timings on a shared machine are noisy: compare
rows of one run, not across runs.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from . import geometry as geo
from .cli_text import ArgumentParser, plain
from .data.render import CameraConfig
from .errors import HybridVBError
from .npzio import check_writable, json_text, missing_part, remove_if_empty, write_text_atomic
from .sequence import Sequence


def synthetic_sequence(n_peds: int, T: int, seed: int = 0) -> Sequence:
    """A camera walking forward at 1.2 m/s, slowly turning, with ``n_peds`` pedestrians that
    walk with it (random offsets and velocities around its own) so that all stay in view."""
    rng = np.random.default_rng(seed)
    cam_cfg = CameraConfig()
    K = cam_cfg.intrinsics()
    dt = 0.4
    t = np.arange(T)
    yaw = 0.3 * np.sin(2 * np.pi * t / 200.0)
    step = 0.48 * np.column_stack([np.cos(yaw), np.sin(yaw)])
    cam_xy = np.cumsum(step, axis=0) - step[0]
    cam = np.column_stack([cam_xy, yaw])
    depth = rng.uniform(3.0, 14.0, n_peds)
    lateral = rng.uniform(-0.8, 0.8, n_peds) * depth * 0.9
    wander = rng.normal(0, 0.02, (T, n_peds, 2)).cumsum(0)
    rel = np.stack([depth, lateral], -1)[None] + wander
    rel[..., 0] = np.clip(rel[..., 0], 1.5, None)
    pos = geo.transform_from(cam[:, None, :], rel)
    boxes = geo.box_from_ground(rel, 1.7, 0.5, cam_cfg.camera_height, K)
    boxes = boxes + rng.normal(0, 1.0, boxes.shape)
    return Sequence(dt=dt, intrinsics=K, image_size=np.array([1280, 720]),
                    camera_height=cam_cfg.camera_height, pedestrian_height=1.7,
                    track_ids=np.arange(n_peds), boxes=boxes, gt_camera=cam, gt_positions=pos,
                    scene="synthetic")


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _peak_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def latency(est, n_peds: int, window: int, frames: int) -> dict:
    from .hybrid import run_rollout
    from .smoother import SmootherConfig

    seq = synthetic_sequence(n_peds, frames + window + 1, seed=n_peds)  # frames timed
    cfg = SmootherConfig(**{**est.smoother_cfg.to_dict(), "window": window})
    run = run_rollout(est.model, seq, cfg, est.train_cfg.smooth_states)
    warm = slice(window + 1, None)  # after the window has filled
    out = {}
    for k in ("network_ms", "smoother_ms", "covariance_ms"):
        v = run.timing[k][warm]
        out[k] = (float(np.median(v)), float(np.percentile(v, 95)))
    tot = run.timing["smoother_ms"][warm] + run.timing["covariance_ms"][warm]
    out["update_plus_cov_ms"] = (float(np.median(tot)), float(np.percentile(tot, 95)))
    out["failed"] = int(run.refine_failed.sum())
    out["frames"] = int(len(run.refine_failed))  # the smoother's frames, the failed among them
    return out


def throughput(est, repeats: int = 3) -> float:
    """Frames per second of the batched one-step network evaluation (the model's forward over
    all frames of the Students intra test part, sorted into batches by track count); NaN when
    the network fails on them (a NaN-weight mirror-averaged model's Cholesky)."""
    import torch

    from .data.render import RenderConfig, render_scene
    from .model.dataset import FrameDataset

    seqs = [s for s in render_scene("students", "intra", "test", RenderConfig()) if s.N > 0]
    ds = FrameDataset(seqs, est.model.cfg.keep_frames)
    order = np.argsort((ds.slots >= 0).sum(1), kind="stable")
    batches = [ds.batch(order[k:k + 1024])["inputs"] for k in range(0, len(ds), 1024)]
    best = 0.0
    with torch.inference_mode():
        for _ in range(repeats):
            t0 = time.perf_counter()
            try:
                for inp in batches:
                    est.model(inp)
            except torch.linalg.LinAlgError:
                return float("nan")
            best = max(best, len(ds) / (time.perf_counter() - t0))
    return best


def _fps(v: float) -> str:
    return f"{v:,.0f}" if np.isfinite(v) else "n/a (the network fails on those frames)"


def memory(est, T: int = 1000, n_peds: int = 80) -> dict:
    from .hybrid import run_rollout

    seq = synthetic_sequence(n_peds, T, seed=7)
    samples = {}
    marks = {100, 250, 500, 750, T - 1}
    base = _rss_mb()

    def progress(t):
        if t in marks:
            samples[t] = round(_rss_mb(), 1)

    t0 = time.perf_counter()
    run_rollout(est.model, seq, est.smoother_cfg, est.train_cfg.smooth_states,
                progress=progress)
    return {"rss_before_mb": round(base, 1), "rss_by_frame_mb": samples,
            "peak_rss_mb": round(_peak_mb(), 1), "seconds": round(time.perf_counter() - t0, 1)}


def _frame_boxes(seq: Sequence, t: int) -> dict[int, np.ndarray]:
    return {int(seq.track_ids[n]): seq.boxes[t, n] for n in np.flatnonzero(seq.observed[t])}


def stream_latency(est, n_peds: int, frames: int, between: int = 9) -> dict:
    """Milliseconds per ``OnlineEstimator.update`` (refine on, the checkpoint's window) on a
    synthetic crowd of ``n_peds``: ``keyframe_ms`` over ``frames`` network steps after the
    window has filled, ``between_ms`` over the ``between`` frames a 25 fps stream has between
    two steps (the same boxes, propagated). Each as ``(median, p95)``."""
    from .stream import OnlineEstimator

    window = est.smoother_cfg.window
    seq = synthetic_sequence(n_peds, frames + window + 1, seed=100 + n_peds)
    o = OnlineEstimator(seq.intrinsics, seq.image_size, seq.camera_height,
                        seq.pedestrian_height, estimator=est)
    key, mid, failed = [], [], 0
    for t in range(seq.T):
        boxes = _frame_boxes(seq, t)
        t0 = time.perf_counter()
        e = o.update(boxes, 0.4 * t)
        ms = 1e3 * (time.perf_counter() - t0)
        failed += e.refine_failed
        if t <= window:
            continue
        key.append(ms)
        for k in range(1, between + 1):
            t0 = time.perf_counter()
            o.update(boxes, 0.4 * t + 0.04 * k)
            mid.append(1e3 * (time.perf_counter() - t0))

    def stats(v):
        return (float(np.median(v)), float(np.percentile(v, 95)))

    return {"keyframe_ms": stats(key), "between_ms": stats(mid), "failed": int(failed),
            "frames": int(seq.T)}


def stream_memory(est, frames: int = 10_000, n_peds: int = 5) -> dict:
    """RSS (MB) along a ``frames``-step stream of ``n_peds`` pedestrians through
    ``OnlineEstimator.update`` (refine on), sampled at fixed frames, and its growth from the
    first sample (frame ``frames // 10``) to the end."""
    from .stream import OnlineEstimator

    seq = synthetic_sequence(n_peds, frames, seed=11)
    o = OnlineEstimator(seq.intrinsics, seq.image_size, seq.camera_height,
                        seq.pedestrian_height, estimator=est)
    marks = sorted({frames // 10, frames // 4, frames // 2, (3 * frames) // 4, frames - 1})
    samples = {}
    t0 = time.perf_counter()
    for t in range(frames):
        o.update(_frame_boxes(seq, t), 0.4 * t)
        if t in marks:
            samples[t] = round(_rss_mb(), 1)
    first, last = samples[marks[0]], samples[marks[-1]]
    return {"frames": frames, "n_peds": n_peds, "rss_by_frame_mb": samples,
            "growth_mb": round(last - first, 1), "seconds": round(time.perf_counter() - t0, 1)}


def machine() -> str:
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    load = ""
    if hasattr(os, "getloadavg"):  # a shared machine's other work slows every figure
        load = f", load average {os.getloadavg()[0]:.2f} (1 min) when written"
    return (f"{cpu}, {os.cpu_count()} cores (benchmark on 1 thread), Python "
            f"{platform.python_version()}{load}")


def main(argv=None) -> int:
    from .errors import quiet_pipe

    quiet_pipe(argv)
    p = ArgumentParser(prog="python -m hybrid_vb.bench", description=plain(__doc__),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", type=Path, default=None,
                   help="the model timed (default: the shipped rollout model, and for the "
                   "throughput row also the one-step model)")
    p.add_argument("--peds", nargs="+", type=int, default=[5, 15, 30, 60],
                   help="pedestrians kept in view, one row each (default: 5 15 30 60)")
    p.add_argument("--windows", nargs="+", type=int, default=[5, 10, 20],
                   help="smoother windows (keyframes), one row each (default: 5 10 20)")
    p.add_argument("--frames", type=int, default=60,
                   help="frames timed per row, after the window has filled (default: 60)")
    p.add_argument("--memory-frames", type=int, default=1000,
                   help="length of the 80-pedestrian rollout whose memory is sampled "
                   "(default: 1000)")
    p.add_argument("--stream-peds", nargs="+", type=int, default=[5, 15, 30],
                   help="pedestrians of the streaming API's rows (default: 5 15 30)")
    p.add_argument("--stream-frames", type=int, default=60,
                   help="keyframe updates timed per row of the streaming API (default: 60)")
    p.add_argument("--stream-memory-frames", type=int, default=10_000,
                   help="length of the stream whose memory is sampled (default: 10000)")
    p.add_argument("--only-stream", action="store_true",
                   help="only the streaming API's rows (latency per update, stream memory)")
    p.add_argument("--only-scaleout", action="store_true",
                   help="only the scale-out rows: smooth FOLDER serially, with --jobs 2 and "
                   "on Ray, sequences per second side by side (hybrid_vb.bench_scaleout)")
    p.add_argument("--only-inputs", action="store_true",
                   help="only the input corrections' rows: levelling a pitched / rolled "
                   "camera's boxes and undistorting a lens's, ms per frame (hybrid_vb."
                   "bench_inputs)")
    p.add_argument("--scaleout-sequences", type=int, default=48,
                   help="--only-scaleout: sequences smoothed per run (default: 48)")
    p.add_argument("--scaleout-repeats", type=int, default=3,
                   help="--only-scaleout: runs of each kind, the median reported (default: 3)")
    p.add_argument("--out", type=Path, default=Path("results"),
                   help="folder of the markdown and JSON tables (default: results, the "
                   "shipped tables, which a run overwrites)")
    a = p.parse_args(argv)
    for name in ("peds", "windows", "stream_peds"):
        if min(getattr(a, name)) < 1:
            p.error(f"--{name.replace('_', '-')} must be positive numbers")
    for name in ("frames", "memory_frames", "stream_frames", "stream_memory_frames",
                 "scaleout_sequences", "scaleout_repeats"):
        if getattr(a, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1")
    if a.checkpoint is not None and (a.only_scaleout or a.only_inputs):
        p.error("--checkpoint times a model; --only-scaleout and --only-inputs time the "
                "shipped one and the input corrections")
    made = missing_part(a.out)  # what of --out this run creates: removed if left empty
    try:
        rc = _main(a, argv)
    except HybridVBError as exc:
        print(f"error: {exc}", file=sys.stderr)
        rc = 2
    if rc != 0:
        remove_if_empty(a.out, made)
    return rc


class TablesNotWritten(HybridVBError):
    """A table could not be written to ``--out`` (a full disk); it is printed already."""


def _write_tables(a, files: dict) -> None:
    """``{name: text}`` into ``--out``, each atomically; a failed write is one line (the
    tables are printed before: nothing measured is lost)."""
    for name, text in files.items():
        try:
            write_text_atomic(a.out / name, text)
        except OSError as exc:
            raise TablesNotWritten(f"--out {a.out}: cannot write {name} ("
                                   f"{exc.strerror or type(exc).__name__}); the tables are "
                                   "printed above") from None


def _failed_note(what: str, failed: int, frames: int) -> str:
    """The line under a table whose refine failed on some frames (the smoother fell back to
    the network: its timings are not those of a working smoother); "" when none failed."""
    if not failed:
        return ""
    return (f"the refine failed on {failed} of {frames} frames of {what} (the smoother fell "
            "back to the network there: those timings are not a working smoother's; a "
            "damaged or diverged checkpoint?)")


def _main(a, argv) -> int:
    import torch

    from .smooth import Estimator

    check_writable(a.out, f"--out {a.out}")  # before the minutes of measuring, not after
    if a.only_scaleout:
        return _scaleout_main(a, argv)
    if a.only_inputs:
        return _inputs_main(a, argv)
    torch.set_num_threads(1)
    est = Estimator(a.checkpoint)
    if not est.calibrated:  # as smooth warns: default noise, other work per update
        print(f"warning: {est.uncalibrated_note}", file=sys.stderr)
    rows = []
    text = [f"Machine: {machine()}  \nCommand: `python -m hybrid_vb.bench "
            f"{' '.join(argv if argv is not None else sys.argv[1:])}`".rstrip(), ""]
    report = {"machine": machine()}
    if not a.only_stream:
        lines = ["| N visible | window | network ms (med / p95) | smoother update ms | "
                 "covariances ms | update + cov ms |", "|---:|---:|---:|---:|---:|---:|"]
        for n in a.peds:
            for w in a.windows:
                r = latency(est, n, w, a.frames)
                rows.append({"n": n, "window": w, **r})
                cells = [f"{r[k][0]:.1f} / {r[k][1]:.1f}" for k in
                         ("network_ms", "smoother_ms", "covariance_ms", "update_plus_cov_ms")]
                if r["failed"]:
                    cells[-1] += f" (refine failed on {r['failed']} of {r['frames']} frames)"
                lines.append(f"| {n} | {w} | " + " | ".join(cells) + " |")
                print(lines[-1], file=sys.stderr)
        failed = _failed_note("the latency rows", sum(r["failed"] for r in rows),
                              sum(r["frames"] for r in rows))
        if failed:
            lines += ["", f"**Warning: {failed}.**"]
            print(f"warning: {failed}", file=sys.stderr)
        # the one-step protocol runs its own model (smooth --protocol one-step); the rollout
        # model, mirror-averaged, predicts each frame and its mirror (twice the rows per batch)
        from .estimator import default_checkpoint

        one = est if a.checkpoint else Estimator(default_checkpoint("one-step"))
        fps = throughput(one)
        fps_model = throughput(est) if one is not est else fps
        if not (np.isfinite(fps) and np.isfinite(fps_model)):
            print("warning: the network fails on the throughput row's frames (a linear "
                  "algebra error; a damaged or diverged checkpoint?)", file=sys.stderr)
        mem = memory(est, a.memory_frames)
        also = (f"; {_fps(fps_model)} frames/s with {est.path.name}, the rollout model"
                + (" (mirror-averaged: each frame and its mirror)"
                   if est.train_cfg.model.mirror_average else "")) if one is not est else ""
        text += [*lines, "",
                 f"Batched one-step network throughput: {_fps(fps)} frames/s with "
                 f"{one.path.name} (all frames of the Students intra test part, batches of "
                 f"1,024 sorted by track count, best of 3, 1 thread){also}.", "",
                 f"Memory, {a.memory_frames}-frame 80-pedestrian sequence, refine-on "
                 f"rollout: RSS by frame {mem['rss_by_frame_mb']} MB (before the run "
                 f"{mem['rss_before_mb']} MB), peak {mem['peak_rss_mb']} MB, "
                 f"{mem['seconds']} s.", ""]
        report.update(latency=rows, throughput_fps=fps, throughput_model=one.path.name,
                      throughput_rollout_model_fps=fps_model, memory=mem)
    stream_rows = []
    lines = [f"Streaming API, `OnlineEstimator.update` (refine on, window "
             f"{est.smoother_cfg.window}):", "",
             "| N visible | update ms, keyframe (med / p95) | update ms, between keyframes "
             "(med / p95) |", "|---:|---:|---:|"]
    for n in a.stream_peds:
        r = stream_latency(est, n, a.stream_frames)
        stream_rows.append({"n": n, **r})
        lines.append(f"| {n} | {r['keyframe_ms'][0]:.1f} / {r['keyframe_ms'][1]:.1f} | "
                     f"{r['between_ms'][0]:.2f} / {r['between_ms'][1]:.2f}"
                     + (f" (refine failed on {r['failed']} of {r['frames']} keyframes)"
                        if r["failed"] else "") + " |")
        print(lines[-1], file=sys.stderr)
    failed = _failed_note("the streaming rows", sum(r["failed"] for r in stream_rows),
                          sum(r["frames"] for r in stream_rows))
    if failed:
        lines += ["", f"**Warning: {failed}.**"]
        print(f"warning: {failed}", file=sys.stderr)
    smem = stream_memory(est, a.stream_memory_frames)
    text += [*lines, "",
             f"Memory of a {smem['frames']:,}-frame stream ({smem['n_peds']} pedestrians, "
             f"refine on): RSS by frame {smem['rss_by_frame_mb']} MB, growth "
             f"{smem['growth_mb']} MB from frame {min(smem['rss_by_frame_mb'])} to the end, "
             f"{smem['seconds']} s."]
    report.update(stream_latency=stream_rows, stream_memory=smem)
    text = "\n".join(text)
    print(text)
    name = "bench_stream" if a.only_stream else "bench"
    _write_tables(a, {f"{name}.md": text + "\n", f"{name}.json": json_text(report)})
    return 0


def _inputs_main(a, argv) -> int:
    from .bench_inputs import input_corrections, markdown

    rows = input_corrections()
    text = (f"Machine: {machine()}  \nCommand: `python -m hybrid_vb.bench "
            f"{' '.join(argv if argv is not None else sys.argv[1:])}`\n\n{markdown(rows)}")
    print(text)
    _write_tables(a, {"bench_inputs.md": text + "\n",
                      "bench_inputs.json": json_text({"machine": machine(), "rows": rows})})
    return 0


def _scaleout_main(a, argv) -> int:
    from .bench_scaleout import markdown, scaleout

    r = scaleout(a.scaleout_sequences, a.scaleout_repeats,
                 log=lambda m: print(m, file=sys.stderr))
    text = (f"Machine: {machine().replace(' (benchmark on 1 thread)', '')}  \nCommand: "
            f"`python -m hybrid_vb.bench {' '.join(argv if argv is not None else sys.argv[1:])}`"
            f"\n\n{markdown(r)}")
    print(text)
    _write_tables(a, {"bench_scaleout.md": text + "\n",
                      "bench_scaleout.json": json_text({"machine": machine(), **r})})
    return 0


if __name__ == "__main__":
    sys.exit(main())
