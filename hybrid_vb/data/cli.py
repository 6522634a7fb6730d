"""``python -m hybrid_vb.data``: build ego-view sequences from ETH/UCY, bring your own
(a tracker's MOT file, a robot's TUM odometry), validate files, count. ``python -m
hybrid_vb.data COMMAND --help`` explains each command.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import HybridVBError, run_cli
from ..sequence import load_sequence, save_sequence
from .cli_parser import build_parser
from .mot import camera_intrinsics, frame_gcd, import_mot, write_mot
from .render import CameraConfig, RenderConfig, count_pieces, observer_lengths, render_scene
from .splits import available_parts


def _render_config(args, condition: str) -> RenderConfig:
    import math

    w, h = args.image_size  # named by the options (the configs name their fields)
    if w <= 0 or h <= 0:
        raise HybridVBError(f"--image-size must be a width and height > 0 px, got {w} {h}")
    if not (math.isfinite(args.camera_height) and args.camera_height > 0):
        raise HybridVBError(f"--camera-height must be a finite number > 0 m, got "
                            f"{args.camera_height:g}")
    if getattr(args, "min_frames", 8) < 2:
        raise HybridVBError(f"--min-frames must be >= 2 (a sequence has 2 frames at least), "
                            f"got {args.min_frames}")
    cam = CameraConfig(image_width=args.image_size[0], image_height=args.image_size[1],
                       hfov_deg=args.fov, camera_height=args.camera_height)
    cam.intrinsics()  # validates the camera
    return RenderConfig(camera=cam, condition=condition,
                        min_frames=getattr(args, "min_frames", 8),
                        clip_to_image=getattr(args, "clip_boxes", False))


def _file_name(seq) -> str:
    return (f"{seq.scene}_{seq.extras['split']}_{seq.extras['part']}_"
            f"{seq.extras['render_condition']}_obs{seq.observer_id}_f{seq.frame_ids[0]}.npz")


def _check_observers(args, parts: list[str], min_frames: int) -> None:
    """Refuse (one line) a ``--observer`` id that no part built would render, saying where it
    is instead: before anything is rendered or a folder made."""
    here = {part: observer_lengths(args.scene, args.split, part) for part in parts}
    missing = sorted({o for o in args.observer
                      if not any(n.get(o, 0) >= min_frames for n in here.values())})
    if not missing:
        return
    every = {part: here[part] if part in here else observer_lengths(args.scene, args.split, part)
             for part in available_parts(args.scene)}
    why = []
    for o in missing:
        short = {p: here[p][o] for p in parts if o in here[p]}
        elsewhere = [p for p in every if p not in parts and every[p].get(o, 0) >= min_frames]
        if short:
            also = f", but is in the {'/'.join(elsewhere)} part" if elsewhere else ""
            why.append(f"{o} has only {max(short.values())} frames in "
                       f"{'/'.join(short)}, fewer than --min-frames {min_frames}{also}")
        elif elsewhere:
            why.append(f"{o} is in the {'/'.join(elsewhere)} part, not this one")
        elif o in set().union(*every.values()):
            why.append(f"{o} has fewer than --min-frames {min_frames} frames in every part")
        else:
            why.append(f"{o} is no pedestrian of {args.scene}")
    ids = ", ".join(map(str, missing))
    raise HybridVBError(f"--observer {ids}: never rendered in {args.scene} {args.split} "
                        f"{', '.join(parts)} ({'; '.join(why)})")


def cmd_build(args) -> int:
    from tqdm import tqdm

    cfg = _render_config(args, args.condition)
    parts = [args.part] if args.part else list(available_parts(args.scene))
    if args.part and args.part not in available_parts(args.scene):
        raise HybridVBError(f"--part {args.part}: scene '{args.scene}' is held out; it has only "
                            "a 'test' part")
    if args.odometry != "none":
        from .odometry import parse_params, with_odometry

        ocfg = parse_params(args.odometry_params, args.odometry)
    elif args.odometry_params:
        raise HybridVBError("--odometry-params needs --odometry wheel or gyro")
    if args.observer:
        _check_observers(args, parts, cfg.min_frames)
    totals = {part: count_pieces(args.scene, args.split, part, cfg.min_frames) for part in parts}
    if not any(totals.values()):  # refused, not "wrote 0 sequences" into an empty folder
        longest = max((n for part in parts
                       for n in observer_lengths(args.scene, args.split, part).values()),
                      default=0)
        raise HybridVBError(f"--min-frames {cfg.min_frames}: no observer of {args.scene} "
                            f"{args.split} {', '.join(parts)} walks that long (the longest "
                            f"piece has {longest} frames); nothing to write")
    from ..npzio import check_writable

    for part in parts:  # before the rendering, not after it
        check_writable(args.out if args.part else args.out / part, f"--out {args.out}")
    n_seq = n_frames = n_vis = 0
    written: dict[Path, set[str]] = {}  # folder -> the file names this build wrote there
    for part in parts:
        out = args.out if args.part else args.out / part
        names = written.setdefault(out, set())
        bar = tqdm(total=totals[part], desc=f"{args.scene}/{part}", unit="seq",
                   disable=args.quiet or None, file=sys.stderr)
        for seq in render_scene(args.scene, args.split, part, cfg, seed=args.seed):
            bar.update(1)
            if args.observer and seq.observer_id not in args.observer:
                continue
            if args.odometry != "none":
                seq = with_odometry(seq, ocfg,
                                    args.seed if args.odometry_seed is None
                                    else args.odometry_seed)
            save_sequence(seq, out / _file_name(seq))
            names.add(_file_name(seq))
            n_seq += 1
            n_frames += seq.T
            n_vis += int(seq.observed.sum())
        bar.close()
    mean_vis = n_vis / n_frames if n_frames else 0.0
    where = ", ".join(map(str, written))
    print(f"wrote {n_seq} sequence{'s' * (n_seq != 1)}, {n_frames} frames, {mean_vis:.2f} "
          f"visible pedestrians per frame ({args.scene}, {args.split}, {args.condition}) to "
          f"{where}")
    _warn_mixed(written)
    return 0


def _warn_mixed(written: dict[Path, set[str]]) -> None:
    """One stderr line when a folder built into holds sequence files this build did not
    write (an earlier build's, another seed or --min-frames): not refused, since a rerun
    into the same folder overwrites the same names."""
    other = {d: sum(1 for f in d.glob("*.npz")
                    if f.name not in names and not f.name.endswith(".result.npz"))
             for d, names in written.items()}
    other = {d: n for d, n in other.items() if n}
    if other:
        n = sum(other.values())
        held = ", ".join(f"{d} holds {k}" if i == 0 else f"{d} {k}"
                         for i, (d, k) in enumerate(other.items()))
        print(f"warning: a folder of mixed builds: {held} .npz file{'s' * (n != 1)} this "
              "build did not write; build into an empty folder to keep builds apart",
              file=sys.stderr)


def cmd_upsample(args) -> int:
    from ..npzio import check_distinct, check_writable
    from ..smooth_jobs import expand_inputs
    from .upsample import check_upsample, upsample_sequence

    if args.factor < 2:
        raise HybridVBError(f"--factor must be >= 2, got {args.factor}")
    files = expand_inputs(args.inputs)  # a folder's *.result.npz left out, as smooth does
    if not files:
        raise HybridVBError("no input files")
    named: dict[str, Path] = {}
    for f in files:  # each is written to --out under its own name
        if f.name in named:
            raise HybridVBError(f"the inputs {named[f.name]} and {f} share the name {f.name}: "
                                f"both would be written to {args.out / f.name}; upsample "
                                "them into different --out folders")
        named[f.name] = f
    check_distinct([(f"--out {args.out}: {f.name}", args.out / f.name) for f in files],
                   [(f"the input {f}", f) for f in files])
    for f in files:  # every input read and checked before the first file is written
        check_upsample(load_sequence(f), args.factor, where=str(f))
    check_writable(args.out, f"--out {args.out}")
    for f in files:
        seq = upsample_sequence(load_sequence(f), args.factor, args.seed, where=str(f))
        save_sequence(seq, args.out / f.name)
    print(f"wrote {len(files)} sequence{'s' * (len(files) != 1)} at {args.factor}x the frame "
          f"rate to {args.out}")
    return 0


def cmd_validate(args) -> int:
    from ..smooth_jobs import expand_inputs, smooth_verdict

    bad = 0
    empty: list[str] = []  # a folder's *.result.npz left out, as smooth does
    files = expand_inputs(args.files, errors=empty)
    for msg in empty:  # said, not skipped silently (smooth refuses such a folder)
        print(f"EMPTY {msg}")
    if not files:
        print("error: no files to validate", file=sys.stderr)
        return 2
    for f in files:
        try:
            seq = load_sequence(f)
        except HybridVBError as exc:
            print(f"INVALID {exc}")
            bad += 1
        except Exception as exc:  # never a traceback, whatever the file holds
            print(f"INVALID {f}: unreadable ({type(exc).__name__}: {exc})")
            bad += 1
        else:
            refusal, notes = smooth_verdict(seq, str(f))
            if refusal:  # well formed, but smooth cannot run it
                print(f"UNUSABLE {refusal}")
                bad += 1
                continue
            print(f"ok {f}: T={seq.T}, N={seq.N}, {int(seq.observed.sum())} boxes")
            for note in notes:
                print(f"  note: {note}")
    if bad or empty:
        print(f"{bad} of {len(files)} files invalid or unusable"
              + (f"; {len(empty)} folder{'s' * (len(empty) > 1)} without .npz files"
                 if empty else ""), file=sys.stderr)
    return 2 if bad or empty else 0


def cmd_check_camera(args) -> int:
    import math

    from tqdm import tqdm

    from ..smooth_jobs import expand_inputs
    from .camera_check import MIN_BOXES, MIN_TRACKS, check_camera

    files = expand_inputs(args.files)  # a folder's *.result.npz left out, as smooth does
    if not files:
        raise HybridVBError("no sequence files given")
    if args.bootstrap < 1:
        raise HybridVBError(f"--bootstrap must be >= 1, got {args.bootstrap}")
    seqs = [load_sequence(f) for f in files]
    for f, q in zip(files, seqs):
        if not (np.allclose(q.intrinsics, seqs[0].intrinsics)
                and np.array_equal(q.image_size, seqs[0].image_size)):
            raise HybridVBError(f"{f}: another camera than {files[0]}'s (intrinsics or image "
                                "size); check each camera on its own")
        if (q.camera_height, q.pedestrian_height) != (seqs[0].camera_height,
                                                      seqs[0].pedestrian_height):
            raise HybridVBError(f"{f}: another camera or pedestrian height than {files[0]}'s; "
                                "check each mounting on its own")
    # the bootstrap's draws take about 0.1 s each: a bar over them (stderr; --quiet: none)
    bar = tqdm(total=args.bootstrap * (1 + len(files) * args.per_file), desc="check-camera",
               unit="draw", leave=False, disable=args.quiet or None, file=sys.stderr)
    if args.per_file:
        for f, q in zip(files, seqs):
            one = check_camera(q, bootstrap=args.bootstrap, progress=bar.update)
            bar.write(f"{f}: " + ("too few boxes or tracks" if one is None else
                              f"pitch {math.degrees(one.pitch):+.2f} +- "
                              f"{math.degrees(one.pitch_std):.2f} deg (+ = down), roll "
                              f"{math.degrees(one.roll):+.2f} +- "
                              f"{math.degrees(one.roll_std):.2f} deg, camera / "
                              f"pedestrian height {one.ratio:.3f} +- {one.ratio_std:.3f}, "
                              f"{one.n_boxes} boxes"))
    c = check_camera(seqs, bootstrap=args.bootstrap, progress=bar.update)
    bar.close()
    what = f"{len(files)} file{'s' if len(files) > 1 else ''}"
    if c is None:
        raise HybridVBError(f"{what}: fewer than {MIN_BOXES} boxes inside the image or "
                            f"{MIN_TRACKS} tracks: nothing to tell the camera from")
    q = seqs[0]
    deg, sd = math.degrees(c.pitch), math.degrees(c.pitch_std)
    said = q.camera_height / q.pedestrian_height
    print(f"{what}, {c.n_boxes} boxes of {c.n_tracks} tracks inside the image:")
    print(f"  horizon row {c.horizon_row:.1f} px (the file's cy {q.intrinsics[1, 2]:g}): the "
          f"camera looks {abs(deg):.2f} +- {sd:.2f} deg {'up' if deg < -0.005 else 'down'} "
          f"beyond what the file says, or its cy should be {c.horizon_row:.1f}")
    print(f"  camera height / pedestrian height {c.ratio:.3f} +- {c.ratio_std:.3f} (the file: "
          f"{q.camera_height:g} / {q.pedestrian_height:g} = {said:.3f}); with "
          f"{q.pedestrian_height:g} m people the camera is at {c.ratio * q.pedestrian_height:.2f} "
          f"m")
    rdeg, rsd = math.degrees(c.roll), math.degrees(c.roll_std)
    print(f"  roll {abs(rdeg):.2f} +- {rsd:.2f} deg, the image's "
          f"{'right' if rdeg >= 0 else 'left'} side lower")
    pitched, rolled = abs(deg) > max(3 * sd, 0.5), abs(rdeg) > max(3 * rsd, 0.5)
    if pitched or rolled:
        print(f"  -> not level: {_relevel_advice(seqs, deg, rdeg, pitched, rolled)}")
    else:
        print("  -> consistent with a level camera")
    if abs(c.ratio / said - 1) > max(3 * c.ratio_std / said, 0.05):
        print(f"  -> the heights disagree: a camera at {c.ratio * q.pedestrian_height:.2f} m, "
              f"or people {q.camera_height / c.ratio:.2f} m tall (--camera-height / "
              "--pedestrian-height)")
    return 0


def _relevel_advice(seqs, deg: float, rdeg: float, pitched: bool, rolled: bool) -> str:
    """What to re-import with, for a residual pitch ``deg`` / roll ``rdeg`` (degrees, + =
    down / right side lower) found on files that import-mot may have levelled already: the
    angles to give are the ones applied plus the residual (about one axis each, they add)."""
    if any("levelled_attitude_deg" in q.extras for q in seqs):
        parts = [f for f, on in ((f"{deg:+.1f} deg to its pitch", pitched),
                                 (f"{rdeg:+.1f} deg to its roll", rolled)) if on]
        return (f"the --attitude file it was levelled by is off: add {' and '.join(parts)} "
                "column and re-import (data import-mot)")
    done = {(float(q.extras.get("levelled_pitch_deg", 0.0)),
             float(q.extras.get("levelled_roll_deg", 0.0))) for q in seqs}
    if len(done) > 1:
        return ("the files were levelled by different --pitch / --roll: re-import each with "
                f"its own plus {deg:+.1f} deg pitch, {rdeg:+.1f} deg roll (data import-mot)")
    import math

    (p0, r0), = done
    axes = [("pitch", p0, p0 + deg, pitched or p0 != 0.0),
            ("roll", r0, r0 + rdeg, rolled or r0 != 0.0)]
    flags = " ".join(f"--{a} {total:.1f}" for a, _, total, on in axes if on)
    live = ", ".join(f"{a}={math.radians(total):.4f}" for a, _, total, on in axes if on)
    was = " and ".join(f"--{a} {v:g}" for a, v, _, _ in axes if v)
    told = f"; the whole angles, the file was levelled by {was} already" if was else ""
    return f"re-import with {flags} (data import-mot{told}), or OnlineEstimator({live}) live"


def cmd_stats(args) -> int:
    rows = ["| scene | split | part | condition | sequences | frames | visible peds / frame |",
            "|---|---|---|---|---:|---:|---:|"]
    for scene in args.scenes:
        for part in available_parts(scene):
            for cond in args.conditions:
                cfg = _render_config(args, cond)
                n = f = v = 0
                for seq in render_scene(scene, args.split, part, cfg, seed=args.seed):
                    n += 1
                    f += seq.T
                    v += int(seq.observed.sum())
                rows.append(f"| {scene} | {args.split} | {part} | {cond} | {n} | {f} | "
                            f"{(v / f if f else 0):.2f} |")
                print(rows[-1], file=sys.stderr)  # each row as it comes
    print("\n".join(rows))
    return 0


def _check_out(args, kind: str) -> None:
    """``--out FILE``: no folder in its place, and its folder (where it is there) takes
    files; a missing one is made by the write."""
    from ..npzio import check_output_file

    check_output_file(args.out, f"--out {args.out}", kind, make_folder=False)


def cmd_import_mot(args) -> int:
    from ..npzio import check_distinct

    check_distinct([("--out", args.out)], [("the track file read", args.tracks),
                                           ("--attitude", args.attitude)])
    _check_out(args, "SEQ.npz")
    K = camera_intrinsics(*args.intrinsics)
    if args.fisheye is not None:
        from ..undistort import fisheye

        if args.distortion is not None:
            raise HybridVBError("--fisheye and --distortion are two lens models: give one")
        try:
            args.distortion = fisheye(args.fisheye, "--fisheye")
        except ValueError as exc:
            raise HybridVBError(str(exc)) from None
    seq, table = import_mot(args.tracks, args.out, fps=args.fps, intrinsics=K,
                            image_size=tuple(args.image_size), camera_height=args.camera_height,
                            pedestrian_height=args.pedestrian_height, min_conf=args.min_conf,
                            frame_step=args.frame_step, pitch_deg=args.pitch,
                            roll_deg=args.roll, attitude=args.attitude,
                            distortion=args.distortion, frame_offset=args.frame_offset)
    from ..smooth_jobs import smooth_verdict

    # a rate, a camera or boxes smooth will refuse or drop: say so now, not at the first run
    refusal, notes = smooth_verdict(seq, str(args.out))
    outside = int(seq.extras.get("mot_dropped_outside", 0))
    if outside:  # judged before the boxes were undistorted / levelled (FORMAT.md)
        notes.insert(0, f"{args.tracks}: {outside} box{'es' if outside > 1 else ''} wholly "
                     f"outside the {args.image_size[0]} x {args.image_size[1]} image left out")
    if refusal:
        print(f"warning: smooth will refuse this file: {refusal}", file=sys.stderr)
    for note in notes:
        print(f"warning: {note}", file=sys.stderr)
    empty = ~seq.observed.any(1)  # the longest run of frames without a box: a stray row?
    if empty.any():
        edges = np.flatnonzero(np.diff(np.r_[0, empty.astype(np.int8), 0]))
        a, b = max(zip(edges[::2], edges[1::2]), key=lambda r: r[1] - r[0])
        if (b - a) * float(seq.dt) >= 2.0:
            ids = np.arange(1, seq.T + 1) if seq.frame_ids is None else np.asarray(seq.frame_ids)
            print(f"note: {b - a} frames in a row ({ids[a]}..{ids[b - 1]}, "
                  f"{(b - a) * float(seq.dt):.1f} s) have no box (a stray row far from the "
                  "others?)", file=sys.stderr)
    step = frame_gcd(table)
    if args.frame_step == 1 and step > 1:
        print(f"note: the frame numbers step by {step}; --frame-step {step} would skip the "
              "empty frames in between", file=sys.stderr)
    dropped = f"conf < {args.min_conf:g}" if args.min_conf is not None else "no --min-conf"
    levelled = (f", boxes levelled from {args.pitch:g} deg of pitch and {args.roll:g} of roll"
                if args.pitch or args.roll else "")
    if args.attitude is not None:
        levelled = f", boxes levelled frame by frame ({args.attitude})"
    if args.distortion is not None:
        # NaN: beyond the lens model (the boxes left out as outside the image already were)
        lost = len(table.frames) - outside - int(seq.observed.sum())
        levelled = (f", boxes undistorted{levelled}" + (
            f" ({lost} of {len(table.frames) - outside} dropped: beyond where the lens model "
            "can be undone; check the coefficients)" if lost > 0 else ""))
    print(f"imported {args.tracks}: {seq.T} frames ({seq.frame_ids[0]}..{seq.frame_ids[-1]}), "
          f"{seq.N} tracks, {int(seq.observed.sum())} boxes, {table.n_dropped} low-confidence "
          f"rows dropped ({dropped}){levelled}; wrote {args.out}")
    return 0


def cmd_export_mot(args) -> int:
    from ..npzio import check_distinct

    check_distinct([("--out", args.out)], [("the sequence read", args.sequence)])
    _check_out(args, "TRACKS.txt")
    seq = load_sequence(args.sequence)
    n = write_mot(seq, args.out, frame_offset=args.frame_offset)
    print(f"wrote {n} boxes of {seq.N} tracks over {seq.T} frames to {args.out}")
    return 0


def cmd_add_odometry(args) -> int:
    from ..npzio import check_distinct
    from .odometry_import import add_odometry, video_offset

    check_distinct([("--out", args.out)], [("--tum", args.tum)])
    _check_out(args, "OUT.npz")
    before = load_sequence(args.sequence)
    had = before.odometry is not None  # said below: it is replaced
    seq, log, missing = add_odometry(args.sequence, args.tum, args.out, args.sigma,
                                     kind=args.kind, first_frame_time=args.first_frame_time,
                                     max_gap=args.max_gap, mount=args.mount)
    steps = seq.T - 1
    print(f"{args.tum}: {log.t.size} poses over {log.t[-1] - log.t[0]:.2f} s (tilt "
          f"{log.tilt_deg:.1f} deg); {steps - missing} of {steps} frame steps with a "
          f"{args.kind} reading{f', {missing} without' if missing else ''}; wrote {args.out}")
    off = video_offset(before)
    if args.first_frame_time is None and off:  # the sequence starts after the video does
        print(f"note: the first box is in MOT frame {int(before.frame_ids[0])}, {off:.3f} s "
              f"into the video, and that frame was put at the log's first pose "
              f"({log.t[0]:.3f} s); if the log started with the video, pass "
              f"--first-frame-time {log.t[0] + off:.3f}", file=sys.stderr)
    if had:
        print(f"note: {args.sequence} had odometry already; {args.out} holds the log's "
              "readings instead (and no simulated odometry's parameters)", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    from ..errors import quiet_pipe

    quiet_pipe(argv)
    args = build_parser().parse_args(argv)
    np.seterr(all="ignore")
    commands = {"build": cmd_build, "validate": cmd_validate, "stats": cmd_stats,
                "upsample": cmd_upsample, "import-mot": cmd_import_mot,
                "export-mot": cmd_export_mot, "add-odometry": cmd_add_odometry,
                "check-camera": cmd_check_camera}
    return run_cli(commands[args.cmd], args)


if __name__ == "__main__":
    sys.exit(main())
