"""``python -m hybrid_vb.smooth SEQ.npz [more files or folders]``: the main job.

Reads ``sequence.npz`` files (FORMAT.md), runs the ViewBirdiformer network alone (refine-off)
and, with ``--refine on``, the hybrid estimator (network + sliding-window GTSAM smoother), and
writes one ``result.npz`` per input with both estimates and their covariances. With ground truth
in the input it prints a refine-off vs refine-on table (dx, dx_rel, dr, dt, in95, ms per
frame); with several inputs, one pooled table. ``--protocol one-step`` (the paper's protocol)
needs the ground truth of every frame; ``rollout`` (the default) never reads it.

The file's ``dt`` is honoured: the network steps 0.4 s, so a sequence at another rate (25 or
30 fps video) is estimated on the frames nearest each 0.4 s step and the result still has one
row per input frame (the others interpolated, ``keyframe`` marks which); a rate whose frames
miss the steps (0.3 s) or lie further apart than one step (1 s) is refused in one line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .errors import ConfigError, HybridVBError
from .sequence import Sequence, load_sequence, save_result

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "vb_i_all_noisy.pt"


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
    p.add_argument("--estimate", choices=("online", "smoothed"), default="online",
                   help="online: frame t from the boxes up to t (default, what a robot has); "
                   "smoothed: frame t once the window has moved past it (the boxes up to "
                   "t + window; more accurate, one more marginal per frame; rollout with "
                   "--refine on). The other kind is written too, under online_* / smoothed_*")
    p.add_argument("--checkpoint", type=Path, default=None,
                   help=f"trained model (default: the shipped {DEFAULT_CHECKPOINT.name})")
    p.add_argument("--window", type=int, default=None,
                   help="frames in the smoother's window (default: the checkpoint's, 10)")
    p.add_argument("--out", type=Path, default=None,
                   help="result file (one input) or folder (default: ./<input name>.result.npz)")
    p.add_argument("--plot", type=Path, default=None, metavar="FILE.png",
                   help="trajectories over the ground truth with 2-sigma ellipses (first input)")
    p.add_argument("--json", type=Path, default=None, help="also write the metrics table here")
    p.add_argument("--quiet", action="store_true", help="no progress bars, no table")
    return p


def expand_inputs(paths: list[Path]) -> list[Path]:
    out = []
    for p in paths:
        if p.is_dir():
            found = sorted(p.glob("*.npz"))
            if not found:
                raise ConfigError(f"{p}: folder holds no .npz file")
            out.extend(f for f in found if not f.name.endswith(".result.npz"))
        else:
            out.append(p)
    return out


def output_path(src: Path, out: Path | None, n_inputs: int) -> Path:
    name = src.name[:-4] if src.name.endswith(".npz") else src.name
    if out is None:
        return Path.cwd() / f"{name}.result.npz"
    if n_inputs == 1 and out.suffix == ".npz":
        return out
    return out / f"{name}.result.npz"


class Estimator:
    """A checkpoint's network and calibrated smoother, ready to run on sequences."""

    def __init__(self, checkpoint: Path | None = None, window: int | None = None):
        import torch

        from .model.checkpoint import load_checkpoint
        from .smoother import SmootherConfig

        torch.set_num_threads(1)
        path = checkpoint or DEFAULT_CHECKPOINT
        self.model, self.train_cfg, calib, self.meta = load_checkpoint(path)
        if not getattr(self.model, "predicts_camera", True):
            raise ConfigError(f"--checkpoint {path}: a TransMotion model estimates no camera; "
                              "use a ViewBirdiformer checkpoint")
        self.smoother_cfg = SmootherConfig.from_dict(calib.get("smoother", {}))
        # the one-step protocol's own calibration (far more accurate predictions), if stored
        self.one_step_cfg = SmootherConfig.from_dict(calib.get("smoother_one_step",
                                                               calib.get("smoother", {})))
        if window is not None:
            if window < 2:
                raise ConfigError(f"--window must be >= 2, got {window}")
            self.smoother_cfg.window = window
            self.one_step_cfg.window = window
        self.calibrated = "smoother" in calib
        self.path = path

    def run(self, seq: Sequence, protocol: str, refine: bool, progress=None,
            estimate: str = "online", where: str = "sequence"):
        """Returns ``(Result, raw_seconds, refined_seconds)``; ``estimate`` as
        :func:`hybrid_vb.hybrid.to_result` (``"smoothed"``: rollout, refine on).

        A sequence at another rate than the network's step is estimated on its keyframes and
        expanded to one row per input frame (:mod:`hybrid_vb.framerate`); a rate that cannot
        be served raises :class:`ConfigError` naming ``where``. ``progress(t)`` counts
        keyframes."""
        from .framerate import expand_result, keyframe_sequence, plan_keyframes

        kf = plan_keyframes(seq.dt, seq.T, where=where)
        res, t_raw, t_ref = self._run(keyframe_sequence(seq, kf), protocol, refine, progress,
                                      estimate)
        res = expand_result(res, kf)
        # what exports need without the input file: the clock, frame numbers, camera height
        res.extras["timestamps"] = np.arange(seq.T) * float(seq.dt)
        res.extras["camera_height"] = np.array(float(seq.camera_height))
        if seq.frame_ids is not None:
            res.extras["frame_ids"] = np.asarray(seq.frame_ids, dtype=np.int64)
        return res, t_raw, t_ref

    def _run(self, seq: Sequence, protocol: str, refine: bool, progress, estimate: str):
        from .hybrid import run_one_step, run_rollout, to_result
        from .model.rollout import one_step, one_step_predictions, rollout_sequences

        smooth = self.train_cfg.smooth_states
        t0 = time.perf_counter()
        if protocol == "one-step":
            preds = one_step_predictions(self.model, [seq], smooth)[0]
            raw = one_step(self.model, [seq], smooth)[0]
        else:
            raw = rollout_sequences(self.model, [seq], smooth)[0]
        t_raw = time.perf_counter() - t0
        refined = None
        t1 = time.perf_counter()
        if refine:
            if protocol == "one-step":
                refined = run_one_step(self.model, seq, self.one_step_cfg, smooth, preds)
            else:
                refined = run_rollout(self.model, seq, self.smoother_cfg, smooth,
                                      progress=progress, smoothed_cov=estimate == "smoothed")
        t_ref = time.perf_counter() - t1
        return to_result(seq, refined, raw, protocol, estimate), t_raw, t_ref


def _table(rows: dict[str, dict]) -> str:
    cols = ("dx", "dx_rel", "dr", "dt", "in95", "ms_per_frame")
    head = "| estimate | dx [m] | dx_rel [m] | dr [rad] | dt [m] | in95 | ms / frame |"
    lines = [head, "|---|---:|---:|---:|---:|---:|---:|"]
    for name, m in rows.items():
        cells = []
        for c in cols:
            v = m.get(c, float("nan"))
            cells.append("—" if not np.isfinite(v) else (f"{v:.1f}" if c == "ms_per_frame"
                                                       else f"{v:.3f}"))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    np.seterr(all="ignore")
    try:
        return _main(args)
    except HybridVBError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; results already written are kept", file=sys.stderr)
        return 130


def _main(args) -> int:
    from tqdm import tqdm

    from .framerate import plan_keyframes
    from .metrics import error_terms, summarize

    files = expand_inputs(args.inputs)
    if args.out is not None and len(files) > 1 and args.out.suffix == ".npz":
        raise ConfigError(f"--out {args.out}: several inputs need an output folder")
    if args.estimate == "smoothed" and (args.refine == "off" or args.protocol == "one-step"):
        raise ConfigError("--estimate smoothed needs --refine on and --protocol rollout (the "
                          "smoother's fixed-lag values)")
    est = Estimator(args.checkpoint, args.window)
    refine = args.refine == "on"
    bad = 0
    terms = {"refine-off": [], "refine-on": []}
    times = {"refine-off": [0.0, 0], "refine-on": [0.0, 0]}
    failed_frames = total_frames = 0
    first = None
    bar = tqdm(files, desc="files", unit="file", disable=args.quiet or len(files) < 2 or None,
               file=sys.stderr)
    for path in bar:
        try:
            seq = load_sequence(path)
        except HybridVBError as exc:
            print(f"error: {exc}", file=sys.stderr)
            bad += 1
            continue
        if args.protocol == "one-step" and not seq.has_ground_truth:
            print(f"error: {path}: --protocol one-step needs ground truth (gt_camera and "
                  "gt_positions); this file has none — use --protocol rollout", file=sys.stderr)
            bad += 1
            continue
        try:
            kf = plan_keyframes(seq.dt, seq.T, where=str(path))
        except HybridVBError as exc:
            print(f"error: {exc}", file=sys.stderr)
            bad += 1
            continue
        if not kf.identity and not args.quiet:
            print(f"{path.name}: dt {seq.dt:g} s -> {kf.index.size} keyframes {kf.step:g} s "
                  f"apart of {seq.T} frames; the other rows are interpolated", file=sys.stderr)
        fbar = tqdm(total=kf.index.size - 1, desc=path.name, unit="frame", leave=False,
                    disable=args.quiet or None, file=sys.stderr)
        res, t_raw, t_ref = est.run(seq, args.protocol, refine,
                                    progress=lambda t, bar=fbar: bar.update(1),
                                    estimate=args.estimate, where=str(path))
        fbar.close()
        out = save_result(res, output_path(path, args.out, len(files)))
        n_key = kf.index.size
        total_frames += n_key
        if refine:
            failed_frames += int(res.extras["refine_failed"][kf.index].sum())
        times["refine-off"][0] += t_raw
        times["refine-off"][1] += n_key
        times["refine-on"][0] += t_raw + t_ref
        times["refine-on"][1] += n_key
        if seq.has_ground_truth:
            terms["refine-off"].append(error_terms(seq, res.raw_camera, res.raw_positions,
                                                   args.protocol,
                                                   res.extras["raw_positions_cov"]))
            if refine:
                terms["refine-on"].append(error_terms(seq, res.camera, res.positions,
                                                      args.protocol, res.positions_cov))
        if first is None:
            first = (seq, res)
        if not args.quiet and len(files) == 1:
            print(f"wrote {out}")
    if files and not args.quiet and len(files) > 1:
        dest = args.out or Path.cwd()
        print(f"wrote {len(files) - bad} result files to {dest}")
    rows = {}
    for name in ("refine-off", "refine-on"):
        if terms[name]:
            m = summarize(terms[name])
            m["ms_per_frame"] = 1e3 * times[name][0] / max(times[name][1], 1)
            rows[name] = m
    if rows and not args.quiet:
        n = len(terms["refine-off"])
        print(f"\n{args.protocol} protocol, {n} sequence{'s' if n > 1 else ''} with ground "
              f"truth{' (pooled)' if n > 1 else ''}:")
        print(_table(rows))
        if args.estimate == "smoothed":
            print("refine-on: the fixed-lag smoothed estimate (each frame once the window has "
                  "moved past it)")
    elif first is not None and not args.quiet:
        print("no ground truth in the input: no accuracy printed")
    if refine and not args.quiet and total_frames:
        print(f"refinement fell back to the network on {failed_frames} of {total_frames} "
              "frames")
    if not est.calibrated and refine and not args.quiet:
        print(f"note: {est.path} carries no smoother calibration; default noise used",
              file=sys.stderr)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2, default=float))
    if args.plot is not None and first is not None:
        from .plots import plot_result

        plot_result(first[0], first[1], args.plot)
        if not args.quiet:
            print(f"plot: {args.plot}")
    return 2 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
