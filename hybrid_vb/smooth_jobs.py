"""The inputs and outputs of ``python -m hybrid_vb.smooth`` (:mod:`hybrid_vb.smooth`): the
input files a command line names, each one validated as the run will use it (:class:`Job`),
where its result goes, whether a result already written matches it (``--skip-existing``),
errors as one line, and the printed table."""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .errors import ConfigError, HybridVBError
from .input_digest import KEY as DIGEST_KEY
from .input_digest import input_digest
from .sequence import load_result, load_sequence


def expand_inputs(paths: list[Path], errors: list[str] | None = None) -> list[Path]:
    """Input files: each path as given, each folder's ``*.npz`` (results excluded, sorted);
    duplicates once. A folder without any sequence ``.npz`` file (none, or result files only)
    raises :class:`ConfigError`, or with ``errors`` given adds its one-line message there."""
    out, seen = [], set()
    for p in paths:
        if p.is_dir():
            every = sorted(p.glob("*.npz"))
            found = [f for f in every if not f.name.endswith(".result.npz")]
            if not found:
                msg = (f"{p}: folder holds no .npz file" if not every else
                       f"{p}: folder holds only result files ({len(every)} *.result.npz), no "
                       "sequence to estimate")
                if errors is None:
                    raise ConfigError(msg)
                errors.append(msg)
        else:
            found = [p]
        for f in found:
            key = os.path.abspath(f)
            if key not in seen:
                seen.add(key)
                out.append(f)
    return out


def output_path(src: Path, out: Path | None, n_inputs: int) -> Path:
    """Where the result of input ``src`` goes: ``NAME.result.npz`` in the working folder, or
    in the folder ``out``, or ``out`` itself for a single input named ``*.npz`` that is not an
    existing folder (a folder is a folder whatever its name)."""
    name = src.name[:-4] if src.name.endswith(".npz") else src.name
    if out is None:
        return Path.cwd() / f"{name}.result.npz"
    if n_inputs == 1 and out.suffix == ".npz" and not out.is_dir():
        return out
    return out / f"{name}.result.npz"


def one_line(exc: BaseException, where: str | os.PathLike) -> str:
    """``exc`` as one line that names ``where`` (a user-facing error says it already; anything
    else gets its type), at most 300 characters."""
    if isinstance(exc, OSError) and exc.filename and exc.strerror:  # the file it is about
        return f"{exc.filename}: {exc.strerror}"
    text = " ".join(str(exc).split()) or type(exc).__name__
    if not isinstance(exc, HybridVBError):
        text = f"{type(exc).__name__}: {text}"
    if str(where) not in text:
        text = f"{where}: {text}"
    return text if len(text) <= 300 else text[:297] + "..."


def results_table(rows: dict[str, dict]) -> str:
    """The printed table: one row per estimate (its :func:`~hybrid_vb.metrics.summarize`
    metrics and ``ms_per_frame``), a dash where a metric is not finite; a row whose
    ``sequences`` count is below the largest says over how many it is pooled."""
    cols = ("dx", "dx_rel", "dr", "dt", "in95", "ms_per_frame")
    head = "| estimate | dx [m] | dx_rel [m] | dr [rad] | dt [m] | in95 | ms / frame |"
    lines = [head, "|---|---:|---:|---:|---:|---:|---:|"]
    n_all = max((m.get("sequences", 0) for m in rows.values()), default=0)
    for name, m in rows.items():
        k = m.get("sequences", n_all)
        if k < n_all:  # a row over a subset of the files (odometry rows): said in the row
            name = f"{name} ({k} of {n_all} sequences)"
        cells = []
        for c in cols:
            v = m.get(c, float("nan"))
            cells.append("—" if not np.isfinite(v) else (f"{v:.1f}" if c == "ms_per_frame"
                                                       else f"{v:.3f}"))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


@dataclass
class Job:
    """A validated input: where its result goes and what the summary needs (no arrays)."""

    path: Path
    out: Path
    T: int
    N: int
    track_ids: np.ndarray
    has_gt: bool
    n_key: int
    rate_note: str | None
    dropped: str | None  # what the input rule drops, or None
    no_boxes: bool = False  # not one box in any frame: nothing for the smoother to use
    pitch_note: str | None = None  # the boxes look like a camera far from level
    digest: str = ""  # input_digest of what the run reads (a result of other inputs is redone)
    index: int = 0  # its place among the inputs (the plot's is the first one with a result)


def validate(path: Path, args, n_inputs: int) -> Job:
    """Load and check one input as the run will use it (``args``: smooth's parsed arguments,
    with ``centre_rule`` set); raises a :class:`HybridVBError`."""
    from .framerate import plan_keyframes
    from .inputs import drop_unusable_boxes

    seq = load_sequence(path)
    ran = seq if args.odometry == "on" else replace(seq, odometry=None, odometry_sigma=None)
    if args.protocol == "one-step" and not seq.has_ground_truth:
        raise ConfigError(f"{path}: --protocol one-step needs ground truth (gt_camera and "
                          "gt_positions); this file has none — use --protocol rollout")
    kf = plan_keyframes(seq.dt, seq.T, where=str(path))
    usable, dropped = drop_unusable_boxes(seq, where=str(path), centre=args.centre_rule)
    note = None
    if not kf.identity:
        seen = usable.observed
        lost = int((seen.any(0) & ~seen[kf.index].any(0)).sum())  # boxes between keyframes only
        note = (f"{path.name}: dt {seq.dt:g} s -> {kf.index.size} keyframes {kf.step:g} s apart "
                f"of {seq.T} frames; the other rows are interpolated" + (
                    f"; {lost} track{'s' if lost > 1 else ''} with boxes only between "
                    f"keyframes {'get' if lost > 1 else 'gets'} no estimate" if lost else ""))
    return Job(path=path, out=output_path(path, args.out, n_inputs), T=seq.T, N=seq.N,
               pitch_note=pitch_note(usable, path),
               track_ids=np.asarray(seq.track_ids), has_gt=seq.has_ground_truth,
               n_key=int(kf.index.size), rate_note=note,
               dropped=dropped.describe() if dropped.count else None,
               no_boxes=not bool(seq.observed.any()), digest=input_digest(ran))


#: a file whose boxes look pitched by more than this (deg) is named: a level camera's file
#: reads beyond it 5 times in 1,368 (val, 16 random cameras: scripts/check_camera_val.py), and
#: at 3 deg the estimate is metres off (README, "Bring your own data")
PITCH_WARN_DEG = 3.0


def pitch_note(seq, path: Path) -> str | None:
    """A warning line when ``seq``'s boxes (the usable ones: what smooth keeps of the file's,
    :func:`hybrid_vb.inputs.drop_unusable_boxes`) look like a camera pitched more than
    :data:`PITCH_WARN_DEG` (:func:`hybrid_vb.data.camera_check.check_camera`, no bootstrap:
    some 30 ms), else None."""
    import math

    from .data.camera_check import check_camera

    c = check_camera(seq, bootstrap=0)
    if c is None or abs(math.degrees(c.pitch)) <= PITCH_WARN_DEG:
        return None
    deg = math.degrees(c.pitch)
    return (f"{path.name}: its boxes look like a camera pitched {abs(deg):.1f} deg "
            f"{'down' if deg > 0 else 'up'} (or cy {seq.intrinsics[1, 2]:g} should be "
            f"{c.horizon_row:.0f}): its depths would be wrong; see python -m hybrid_vb.data "
            f"check-camera {path}")


def finished(job: Job, args):
    """The result already written for ``job`` when it loads and matches the input (its
    ``input_digest``: the same boxes, camera and odometry; a result written before the key is
    made again) and the options (protocol, refine, estimate kind, solve, priors, ramps, jump
    gate, the smoother's window where one ran (a result without the key is made again),
    checkpoint), else None."""
    if not job.out.is_file():
        return None
    try:
        res = load_result(job.out)
    except HybridVBError:
        return None
    ex = res.extras
    same = (res.T == job.T and res.N == job.N and np.array_equal(res.track_ids, job.track_ids)
            and res.protocol == args.protocol
            and str(ex.get("refine", np.array(""))) == args.refine
            and str(ex.get("estimate_kind", np.array("online"))) == args.estimate
            and str(ex.get("speed_prior", np.array("default"))) == args.speed_prior
            and str(ex.get("batch_solve", np.array("gn"))) == (args.batch_solve
                                                                or args.batch_solve_default)
            and str(ex.get("robust_motion", np.array("default"))) == args.robust_motion
            and str(ex.get("odometry_ramps", np.array("fixed"))) == args.odometry_ramps
            and str(ex.get("jump_gate", np.array("off"))) == args.jump_gate
            and (args.refine == "off" or args.protocol == "one-step"
                 or int(ex.get("window", np.array(-1))) == (args.window or args.window_default))
            and str(ex.get("checkpoint", np.array(""))) == args.checkpoint_id
            and str(ex.get(DIGEST_KEY, np.array(""))) == job.digest)
    return res if same else None


def smooth_verdict(seq, where: str, checkpoint: Path | None = None) -> tuple[str | None, list]:
    """What ``smooth`` (rollout, ``checkpoint`` or the shipped model's input rule) will make of
    ``seq`` before running it: ``(refusal, notes)``, the one-line reason it refuses the file
    (a frame rate it cannot serve, a camera no image could come from, no usable box) or None,
    and the notes it prints (boxes it drops, a camera that looks pitched). For ``data
    import-mot`` and ``data validate``: said when the file is made, not at the first run."""
    from .estimator import default_checkpoint
    from .framerate import plan_keyframes
    from .inputs import drop_unusable_boxes

    try:
        plan_keyframes(float(seq.dt), seq.T, where=where)
        usable, dropped = drop_unusable_boxes(seq, where=where, centre=_centre_rule(
            Path(checkpoint) if checkpoint else default_checkpoint("rollout")))
    except HybridVBError as exc:
        return str(exc), []
    notes = []
    if dropped.count:
        notes.append(f"{where}: smooth drops {dropped.count} of {int(seq.observed.sum())} "
                     f"boxes as unusable ({dropped.describe().split(' (', 1)[-1]}")
    pitch = pitch_note(usable, Path(where))  # the boxes smooth keeps, as it reads them
    if pitch:
        notes.append(pitch)
    return None, notes


@functools.lru_cache(maxsize=8)
def _centre_rule(checkpoint: Path) -> bool:
    """:func:`hybrid_vb.estimator.centre_rule` of a rollout run, read once per checkpoint (a
    folder of files is validated against one model)."""
    from .estimator import centre_rule

    return centre_rule(checkpoint, "rollout")
