"""The command line: ``python -m hybrid_vb.calibration CHECKPOINT...`` (:func:`main`)."""

from __future__ import annotations

from .run import (
    CALIBRATION_CAMERA_SEED,
    NOT_A_SMOOTHER_MODEL,
    RENDERS_FROM,
    NotSaved,
    calibrate_checkpoint,
)


def chosen_line(path, calib: dict, only: str | None, had: bool) -> str:
    """What a calibration run chose and where it went, in one line (the whole record:
    ``python scripts/checkpoint_table.py PATH``)."""
    c = calib.get("smoother", {})
    accel = c.get("cam_accel_sigma")
    parts = [f"pixel {c.get('pixel_sigma', float('nan')):.3g} px",
             f"feedback {c.get('feedback', '?')}",
             "camera prior " + ("off" if accel is None else
                                "[" + ", ".join(f"{v:.3g}" for v in accel) + "]"),
             f"drift {c.get('drift_mode', '?')} {c.get('drift_sigma', float('nan')):.3g}"]
    what = "calibration" if only is None else f"calibration's {only} part"
    told = "replaced in" if had else "written into"
    return (f"{path}: chosen {', '.join(parts)}; the {what} {told} the checkpoint (in place; "
            f"all of it: python scripts/checkpoint_table.py {path})")


def fitted_line(path, calib: dict) -> str:
    """The smoother settings a calibration fitted, as one line of strict JSON, for a run that
    could not write them into ``path`` (a full disk): nothing computed is lost."""
    from ..npzio import json_text

    keep = {k: calib[k] for k in ("smoother", "smoother_one_step") if k in calib}
    return f"{path}: fitted, not saved: {json_text(keep, indent=None)}"


def interrupted_line(checkpoints, done) -> str:
    """The last line of a run stopped by Ctrl-C: each checkpoint is rewritten atomically once
    its calibration is done, so the one in progress and those after it are as they were."""
    left = [str(ck) for ck in checkpoints if ck not in done]
    said = f"{', '.join(left)} left as {'it was' if len(left) == 1 else 'they were'}"
    if done:
        said += f" (calibrated and rewritten before: {', '.join(map(str, done))})"
    return f"interrupted; {said}"


def main(argv=None) -> int:
    from ..errors import quiet_pipe

    quiet_pipe(argv)
    import sys
    from pathlib import Path

    from .. import parallel
    from ..cli_text import ArgumentParser
    from ..errors import HybridVBError
    from ..npzio import check_writable

    p = ArgumentParser(prog="python -m hybrid_vb.calibration",
                                description="Fit the smoother's noise on a checkpoint's val part "
                                "(pixel and acceleration noise, learned-prior scales) and store "
                                "it in the checkpoint, which is rewritten in place (copy it "
                                "first to keep the old calibration). A model fresh from "
                                "`train` needs this before `smooth` refines well with it. "
                                "Time grows with --max-sequences and --cameras: 77 s with "
                                "--max-sequences 3 on a 2-core machine.")
    p.add_argument("checkpoints", nargs="+", type=Path,
                   help="checkpoints (.pt) to calibrate, each rewritten in place")
    p.add_argument("--max-sequences", type=int, default=40,
                   help="val sequences used per camera (evenly spaced), to bound the time; "
                   "0: all of them (default: 40)")
    parallel.add_arguments(p, "val-accuracy candidates (correlation, camera prior / "
                           "feedback; one task per candidate and val camera)")
    p.add_argument("--only", choices=("camera", "drift", "yaw-drift", "one-step"),
                   default=None,
                   help="keep the stored rollout calibration and redo one part: camera "
                   "(re-choose the within-frame error correlation, then the camera "
                   "constant-velocity prior and the feedback mode "
                   "together, re-fit the drift and the one-step part), drift (re-fit the "
                   "drift ramps of the positions and of the camera's yaw), yaw-drift (the "
                   "yaw's alone) or one-step (the one-step protocol's own scales)")
    p.add_argument("--drift-mode", choices=("network", "covariance"), default="network",
                   help="the drift ramp added to the rollout's covariances: network (the "
                   "network's ego-motion std summed over the steps, times a factor fitted "
                   "for val in95 0.95 over all val cameras pooled) or covariance (a fixed "
                   "std per step, fitted for in95 0.93 on the worst val camera; the ramp "
                   "before 2026-12-15); default: network")
    p.add_argument("--cameras", type=int, default=0, metavar="K",
                   help="render the val part with K random cameras beside the default one "
                   "(0: the two fixed calibration cameras)")
    p.add_argument("--camera-seed", type=int, default=CALIBRATION_CAMERA_SEED,
                   help=f"the draw of --cameras (default: {CALIBRATION_CAMERA_SEED})")
    a = p.parse_args(argv)
    if a.cameras < 0:
        p.error("--cameras must be >= 0")
    if a.max_sequences < 0:  # seqs[::1][:-1] dropped the last val sequence
        p.error(f"--max-sequences must be >= 0 (0: all of them), got {a.max_sequences}")
    if a.camera_seed < 0:
        p.error(f"--camera-seed must be >= 0, got {a.camera_seed}")
    done = []  # the checkpoints calibrated and rewritten
    try:
        # a bad --ray address or no Ray at all: before the minutes of work, not at the
        # first candidate
        backend = parallel.from_args(a, check=True)
        from ..estimator import is_calibrated
        from ..model.checkpoint import load_checkpoint

        had = {}
        for ck in a.checkpoints:  # each is rewritten in place: all checked before the work
            # a one-line error for a bad file, or one without the data it was trained on
            model, _, calib, _ = load_checkpoint(ck, name="", require=RENDERS_FROM)
            had[ck] = is_calibrated(calib)
            if not getattr(model, "predicts_camera", True):
                raise HybridVBError(f"{ck}: {NOT_A_SMOOTHER_MODEL}")
            if a.only is not None and not had[ck]:
                raise HybridVBError(f"{ck}: no calibration to keep (--only {a.only}); "
                                    "calibrate it fully first")
            check_writable(Path(ck).parent, str(ck))
        for ck in a.checkpoints:
            try:
                calib = calibrate_checkpoint(ck, a.max_sequences,
                                             log=lambda m, ck=ck: print(f"{ck}: {m}"),
                                             only=a.only, jobs=backend, cameras=a.cameras,
                                             camera_seed=a.camera_seed,
                                             drift_mode=a.drift_mode)
            except NotSaved as exc:  # the work is done: what it fitted, before the error
                print(fitted_line(ck, exc.calibration))
                raise HybridVBError(f"{exc} (the calibration fitted is printed above)"
                                    + (f"; calibrated and rewritten before: "
                                       f"{', '.join(map(str, done))}" if done else "")) from None
            except (HybridVBError, ValueError) as exc:  # deep in the work: said with the file
                said = str(exc)
                raise HybridVBError(said if said.startswith(str(ck)) else
                                    f"{ck}: {said}") from None
            done.append(ck)
            print(chosen_line(ck, calib, a.only, had[ck]))
    except HybridVBError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a read or write the steps above do not name themselves
        print(f"error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(interrupted_line(a.checkpoints, done), file=sys.stderr)
        return 130
    return 0
