"""``python -m hybrid_vb.export RESULT.npz``: a ``result.npz`` as plain text for other tools.

- ``--csv TRACKS.csv``: one row per estimated pedestrian position (finite ``positions[t, n]``),
  header ``frame,track_id,x,y,cov_xx,cov_xy,cov_yy,source``, in the estimator's world frame
  (the first camera's ground frame, as in result.npz), metres and square metres; ``source``
  says what the row rests on: ``box`` (an estimated frame where the track has a box),
  ``predicted`` (an estimated frame without one: out of view, or its box dropped) or
  ``interpolated`` (a row between the network's keyframes, or after the last; empty in a
  result written before the ``observed`` key).
- ``--tum CAMERA.tum``: the camera trajectory in the TUM RGB-D format
  ``timestamp x y z qx qy qz qw`` that evo (``evo_traj tum CAMERA.tum``, ``evo_ape``,
  ``evo_rpe``) reads. The pose is the camera's **ground frame** (x forward, y left, z up; a
  rotation by yaw about +z), not the optical frame (X right, Y down, Z forward): it is what
  evo's planar tools (``--project_to_plane xy``) expect. z is the camera height.
- ``--truth-tum TRUTH.tum`` (with ``--sequence``): the sequence's true camera trajectory in the
  same frame, timestamps and z, so that ``evo_ape tum TRUTH.tum CAMERA.tum`` (no ``-a``)
  scores the estimate as ``smooth`` does: its mean over the frames after the first is ``dt``.
  (Aligning with ``-a`` would hide the drift that ``dt`` measures, and a mirror error.)

Every number is written at full precision (it parses back to the same float); the files are
written atomically (a temporary file in the target folder, then ``os.replace``), their folders
made when missing, and only once every output has been checked and made. One output may be
``-``, stdout (the lines saying what was written then go to stderr). The CSV's ``frame`` is a
frame number and the TUM file's first column seconds: to join the two, match ``frame`` to the
result's ``frame_ids`` (docs/FORMAT.md, "Exports").
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import geometry as geo
from .cli_text import ArgumentParser, plain
from .errors import ConfigError, run_cli
from .npz_checks import _Checker
from .npzio import check_distinct, check_output_file, write_text_atomic
from .sequence import Result, load_result, load_sequence

__all__ = ["CSV_HEADER", "camera_tum", "frame_timestamps", "main",
           "result_camera_height", "result_dt", "result_frame_ids", "tracks_csv",
           "write_text_atomic"]

CSV_HEADER = "frame,track_id,x,y,cov_xx,cov_xy,cov_yy,source"
DEFAULT_DT = 0.4  # ETH/UCY annotation interval, the timestamp step when nothing says otherwise


def _num(v: float) -> str:
    """Shortest text that parses back to exactly the same float (``nan`` for NaN)."""
    return repr(float(v))


# --------------------------------------------------------------------------- metadata


def result_frame_ids(res: Result, where: str = "result") -> np.ndarray | None:
    """(T,) int frame numbers from the result's ``frame_ids`` key, or None when it has none."""
    if "frame_ids" not in res.extras:
        return None
    return _Checker(where, res.extras).integer("frame_ids", (res.T,)).copy()


def result_dt(res: Result, where: str = "result") -> float | None:
    """Seconds between the result's rows: its ``dt`` key, else its ``input_dt`` key (written
    when the input's frame rate was resampled to the network's step, :mod:`hybrid_vb.framerate`),
    else None."""
    for key in ("dt", "input_dt"):
        if key in res.extras:
            return _Checker(where, res.extras).finite_scalar(key)
    return None


def result_camera_height(res: Result, where: str = "result") -> float | None:
    """Camera height (m) from the result's ``camera_height`` key, or None."""
    if "camera_height" not in res.extras:
        return None
    return _Checker(where, res.extras).finite_scalar("camera_height")


def frame_timestamps(res: Result, frame_ids: np.ndarray | None, dt: float | None,
                     where: str = "result") -> tuple[np.ndarray, str]:
    """(T,) timestamps in seconds for the TUM file, and where they came from (words).

    In order: the result's ``timestamps`` key; else, with ``dt`` (:func:`result_dt`),
    ``frame_ids * dt`` when the frame numbers are consecutive (the source's own clock),
    otherwise ``t * dt`` (sequence frames are ``dt`` apart by definition, and ETH/UCY frame
    numbers step by 6 or 10 per frame, which ``frame_ids * dt`` would stretch); else
    ``t * 0.4`` (the ETH/UCY step).
    """
    T = res.T
    if "timestamps" in res.extras:
        c = _Checker(where, res.extras)
        ts = c.real("timestamps", (T,))
        c.all_finite("timestamps", ts)
        return ts.copy(), "the result's 'timestamps' key"
    if dt is not None:
        if frame_ids is not None and (T < 2 or bool(np.all(np.diff(frame_ids) == 1))):
            return frame_ids.astype(np.float64) * dt, f"frame_ids * dt (dt = {dt:g} s)"
        return np.arange(T, dtype=np.float64) * dt, f"t * dt (dt = {dt:g} s)"
    return (np.arange(T, dtype=np.float64) * DEFAULT_DT,
            f"t * {DEFAULT_DT:g} s (no 'timestamps' or 'dt' key)")


# --------------------------------------------------------------------------- writers


def tracks_csv(res: Result, frame_ids: np.ndarray | None = None,
               relative: bool = False, where: str = "result") -> tuple[str, int]:
    """The pedestrian positions as CSV text and its number of data rows.

    One row ``frame,track_id,x,y,cov_xx,cov_xy,cov_yy,source`` per finite ``positions[t, n]``
    (world frame of result.npz, metres; covariance in m^2 from ``positions_cov``, ``nan``
    where the estimator gave none), ordered by frame then by column of ``track_ids``;
    ``source`` from the result's ``keyframe`` (T,) and ``observed`` (T, N) keys: ``box``,
    ``predicted`` or ``interpolated`` (module docstring; empty without ``observed``).
    ``frame`` is ``frame_ids[t]`` when given ((T,) int), else ``t``. ``relative``: instead
    each track relative to its frame's camera (``rel_positions`` / ``rel_positions_cov``, the
    camera's ground frame: x forward, y left); :class:`ConfigError` when the result has none.
    """
    frames = np.arange(res.T) if frame_ids is None else np.asarray(frame_ids)
    if frames.shape != (res.T,):
        raise ConfigError(f"{where}: frame_ids: expected shape ({res.T},), one per row of the "
                          f"result, got {frames.shape}")
    lines = [CSV_HEADER]
    P, C = res.positions, res.positions_cov
    if relative:
        if "rel_positions" not in res.extras or "rel_positions_cov" not in res.extras:
            raise ConfigError(f"{where}: --relative: no 'rel_positions' key (only a refine-on "
                              "rollout result has them; re-run smooth)")
        P = np.asarray(res.extras["rel_positions"], dtype=np.float64)
        C = np.asarray(res.extras["rel_positions_cov"], dtype=np.float64)
    key = np.asarray(res.extras.get("keyframe", np.ones(res.T, bool)), dtype=bool)
    seen = res.extras.get("observed")
    for t, n in np.argwhere(np.isfinite(P).all(-1)):
        cov = C[t, n]
        source = ("interpolated" if not key[t] else "" if seen is None
                  else "box" if seen[t, n] else "predicted")
        lines.append(",".join([str(int(frames[t])), str(int(res.track_ids[n])),
                               _num(P[t, n, 0]), _num(P[t, n, 1]),
                               _num(cov[0, 0]), _num(cov[0, 1]), _num(cov[1, 1]), source]))
    return "\n".join(lines) + "\n", len(lines) - 1


def camera_tum(res: Result, timestamps: np.ndarray, camera_height: float = 0.0) -> tuple[str, int]:
    """The camera trajectory as TUM text and its number of poses.

    One line ``timestamp x y z qx qy qz qw`` per frame with a finite ``camera[t]``
    (``[x, y, yaw]``, world frame of result.npz): ``z = camera_height`` (m), the unit
    quaternion of a rotation by yaw about +z (``qx = qy = 0, qz = sin(yaw/2),
    qw = cos(yaw/2)``). The pose is the camera's ground frame (x forward, y left, z up), not
    its optical frame. ``timestamps`` (T,) in seconds.
    """
    stamps = np.asarray(timestamps, dtype=np.float64) if timestamps is not None else None
    if stamps is None or stamps.shape != (res.T,):
        raise ConfigError(f"timestamps: expected shape ({res.T},) in seconds, one per row of "
                          f"the result (frame_timestamps makes them), got "
                          f"{None if stamps is None else stamps.shape}")
    timestamps = stamps
    lines = ["# timestamp x y z qx qy qz qw (camera ground frame: x forward, y left, z up)"]
    for t in np.flatnonzero(np.isfinite(res.camera).all(-1)):
        x, y, yaw = (float(v) for v in res.camera[t])
        lines.append(" ".join(_num(v) for v in (timestamps[t], x, y, camera_height, 0.0, 0.0,
                                                math.sin(yaw / 2), math.cos(yaw / 2))))
    return "\n".join(lines) + "\n", len(lines) - 1


# --------------------------------------------------------------------------- CLI


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="python -m hybrid_vb.export", description=plain(__doc__),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("result", type=Path, metavar="RESULT.npz", help="a result.npz (FORMAT.md)")
    p.add_argument("--csv", type=Path, default=None, metavar="TRACKS.csv",
                   help="write the pedestrian positions and covariances here; frame = the "
                   "result's frame_ids (or --sequence's) when known, else t")
    p.add_argument("--relative", action="store_true",
                   help="with --csv: each pedestrian relative to that frame's camera (its "
                   "ground frame, x forward, y left) with that covariance (rel_positions, "
                   "rel_positions_cov: no drift term), instead of the world positions")
    p.add_argument("--tum", type=Path, default=None, metavar="CAMERA.tum",
                   help="write the camera trajectory here (TUM format, for evo). Timestamps: "
                   "the result's 'timestamps' key; else, when the result (or --sequence) has "
                   "dt: frame_ids * dt if its frame_ids are consecutive, t * dt otherwise; "
                   f"else t * {DEFAULT_DT:g} s (the ETH/UCY step)")
    p.add_argument("--truth-tum", type=Path, default=None, metavar="TRUTH.tum",
                   help="with --sequence (which has ground truth): also write its true camera "
                   "trajectory, moved into the result's world frame (the first camera's "
                   "ground frame) with the same timestamps and z, so that `evo_ape tum "
                   "TRUTH.tum CAMERA.tum` compares them without any alignment (its mean over "
                   "the frames after the first is the table's dt)")
    p.add_argument("--camera-height", type=float, default=None, metavar="M",
                   help="z of the TUM poses in metres (default: the result's camera_height "
                   "key, else --sequence's, else 0 with a note)")
    p.add_argument("--sequence", type=Path, default=None, metavar="SEQ.npz",
                   help="the sequence.npz the result was estimated from: supplies frame_ids, "
                   "dt and camera_height where the result has none (same T and track_ids)")
    return p


def _check_camera_height(v: float) -> float:
    if not math.isfinite(v) or v < 0:
        raise ConfigError(f"--camera-height must be a finite number >= 0, got {v}")
    return v


#: each output's option (its attribute) and the file name its help shows
OUTPUTS = (("csv", "TRACKS.csv"), ("tum", "CAMERA.tum"), ("truth_tum", "TRUTH.tum"))
STDOUT = Path("-")  # an output named "-" goes to stdout


def _output_files(args) -> list[tuple[str, Path, str]]:
    """``(option, path, the name its help shows)`` of the outputs written to files, once it
    is checked that none names an input or another output and at most one is stdout."""
    given = [(f"--{flag.replace('_', '-')}", getattr(args, flag), kind)
             for flag, kind in OUTPUTS if getattr(args, flag) is not None]
    dashes = [what for what, path, _ in given if path == STDOUT]
    if len(dashes) > 1:
        raise ConfigError(f"{' and '.join(dashes)}: only one output can go to stdout ('-')")
    files = [(what, path, kind) for what, path, kind in given if path != STDOUT]
    check_distinct([(what, path) for what, path, _ in files],
                   [("the result read", args.result), ("--sequence", args.sequence)])
    return files


def _check_files(files) -> None:
    """No folder where a file goes, each folder takes files (made when missing); where one
    does not, the folders the checks before it made are removed again."""
    made = {d for _, p, _ in files for d in (p.parent, *p.parent.parents) if not d.exists()}
    try:
        for what, path, kind in files:
            check_output_file(path, f"{what} {path}", kind)
    except ConfigError:
        for d in sorted(made, key=lambda d: -len(d.parts)):  # innermost first
            try:
                d.rmdir()
            except OSError:
                pass
        raise


def run(args) -> int:
    if args.csv is None and args.tum is None and args.truth_tum is None:
        raise ConfigError("nothing to write: pick --csv TRACKS.csv and/or --tum CAMERA.tum")
    if args.truth_tum is not None and args.sequence is None:
        raise ConfigError("--truth-tum needs --sequence SEQ.npz (the ground truth is in the "
                          "sequence, not in the result)")
    if args.relative and args.csv is None:
        raise ConfigError("--relative applies to --csv TRACKS.csv, which was not given")
    files = _output_files(args)
    where = str(args.result)
    res = load_result(args.result)
    frame_ids, dt = result_frame_ids(res, where), result_dt(res, where)
    cam_h = None if args.camera_height is None else _check_camera_height(args.camera_height)
    if cam_h is None:
        cam_h = result_camera_height(res, where)
    seq = None
    if args.sequence is not None:
        from .input_digest import check_made_from

        seq = load_sequence(args.sequence)
        if args.truth_tum is not None and seq.gt_camera is None:
            raise ConfigError(f"--truth-tum: --sequence {args.sequence} has no ground truth "
                              "(no 'gt_camera' key)")
        if seq.T != res.T or not np.array_equal(seq.track_ids, res.track_ids):
            raise ConfigError(f"--sequence {args.sequence}: T={seq.T} and {seq.N} track ids do "
                              f"not match the result's T={res.T} and {res.N} track ids")
        check_made_from(res, seq, where, f"--sequence {args.sequence}")
        frame_ids = seq.frame_ids if frame_ids is None else frame_ids
        dt = seq.dt if dt is None else dt
        cam_h = seq.camera_height if cam_h is None else cam_h
    out = []  # (path, text, summary line): every text made before the first is written
    note = None
    if args.csv is not None:
        text, n = tracks_csv(res, frame_ids, relative=args.relative, where=where)
        kind = "positions relative to the camera" if args.relative else "positions"
        out.append((args.csv, text, f"wrote {n} {kind} of {res.N} tracks over {res.T} frames "
                    f"to {args.csv}"))
    if args.tum is not None or args.truth_tum is not None:
        if cam_h is None:
            note = ("note: no camera height (--camera-height, a 'camera_height' key or "
                    "--sequence); the TUM poses have z = 0")
            cam_h = 0.0
        ts, source = frame_timestamps(res, frame_ids, dt, where)
    if args.tum is not None:
        text, n = camera_tum(res, ts, cam_h)
        out.append((args.tum, text, f"wrote {n} camera poses to {args.tum} (timestamps: "
                    f"{source}; z = {cam_h:g} m)"))
    if args.truth_tum is not None:
        truth = replace(res, camera=geo.poses_in_first_frame(seq.gt_camera))
        text, n = camera_tum(truth, ts, cam_h)
        out.append((args.truth_tum, text, f"wrote {n} true camera poses to {args.truth_tum} "
                    "(the first camera's ground frame, as the result)"))
    _check_files(files)
    if note:
        print(note, file=sys.stderr)
    said = sys.stderr if any(path == STDOUT for path, _, _ in out) else sys.stdout
    for path, text, line in out:
        if path == STDOUT:
            sys.stdout.write(text)
            sys.stdout.flush()
            line = line.replace(" to -", " to stdout", 1)
        else:
            write_text_atomic(path, text)
        print(line, file=said)
    return 0


def main(argv: list[str] | None = None) -> int:
    from .errors import quiet_pipe

    quiet_pipe(argv)
    return run_cli(run, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
