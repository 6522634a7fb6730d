"""``python -m hybrid_vb.data``: build ego-view sequences from ETH/UCY, bring your own
(a tracker's MOT file, a robot's TUM odometry), validate files, count. ``python -m
hybrid_vb.data COMMAND --help`` explains each command.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..errors import HybridVBError, run_cli
from ..sequence import load_sequence, save_sequence
from .eth_ucy import HELD_OUT_SCENES, SCENES, TRAIN_SCENES
from .mot import camera_intrinsics, frame_gcd, import_mot, write_mot
from .render import CONDITIONS, CameraConfig, RenderConfig, count_pieces, render_scene
from .splits import SPLITS, available_parts


def _camera_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("camera (defaults: DESIGN.md's 1280x720, 120 deg, 1.6 m)")
    g.add_argument("--image-size", nargs=2, type=int, metavar=("W", "H"), default=(1280, 720),
                   help="image width and height in pixels")
    g.add_argument("--fov", type=float, default=120.0, metavar="DEG",
                   help="horizontal field of view in degrees (square pixels)")
    g.add_argument("--camera-height", type=float, default=1.6, metavar="M",
                   help="optical centre height above the ground in metres")


def _build_parser(sub) -> None:
    """``build``'s arguments (a scene's sequences rendered)."""
    b = sub.add_parser("build", help="render sequence.npz files for one scene",
                       description="Mount a virtual camera on each pedestrian of the scene in "
                       "turn and write one sequence.npz per observer track piece.")
    b.add_argument("--scene", required=True, choices=list(SCENES),
                   help=f"training scenes {', '.join(TRAIN_SCENES)} (train / val / test "
                   f"parts); held out {', '.join(HELD_OUT_SCENES)} (a test part only, never "
                   "for training or tuning; students is UCY's students003, students001 "
                   "another recording)")
    b.add_argument("--condition", required=True, choices=CONDITIONS,
                   help="ideal: exact boxes, equal heights; noisy: 1 px box edges, "
                   "heights N(1.7, 0.07) m, 5%% missed boxes; tracked: the noisy detections "
                   "plus false positives, identities dropped and re-linked by a SORT tracker "
                   "run at 25 fps (ID switches, fragments, false tracks: gt_positions NaN)")
    b.add_argument("--split", required=True, choices=SPLITS,
                   help="intra: 70/10/20 by time per scene; cross: whole scene is 'test', "
                   "90/10 train/val when another scene is tested")
    b.add_argument("--part", choices=("train", "val", "test"),
                   help="one part, written straight into --out (default: every part, each in "
                   "--out/<part>/)")
    b.add_argument("--out", required=True, type=Path, help="output folder")
    b.add_argument("--seed", type=int, default=0, help="noise seed (noisy condition; default: 0)")
    b.add_argument("--observer", type=int, action="append",
                   help="only this observer's pedestrian id (repeatable)")
    b.add_argument("--min-frames", type=int, default=8,
                   help="shortest sequence written, frames (default: 8)")
    b.add_argument("--odometry", choices=("none", "wheel", "gyro"), default="none",
                   help="add simulated odometry from the true camera (FORMAT.md 'odometry'): "
                   "wheel = per-sequence scale error (2 %%) and yaw bias (0.003 rad/step), "
                   "per-step noise 3 %% of the step + 0.5 cm, yaw 0.01 rad; gyro = yaw only, "
                   "same yaw noise and bias (default: none)")
    b.add_argument("--odometry-seed", type=int, default=None,
                   help="seed of the odometry draws (default: --seed)")
    b.add_argument("--odometry-params", default=None, metavar="NAME=VALUE,...",
                   help="another sensor's simulator parameters, e.g. 'scale_std=0.04,"
                   "yaw_bias_std=0.006' (names: scale_std, noise_frac, noise_floor, "
                   "yaw_noise, yaw_bias_std; fractions, m, rad per step); each file stores "
                   "them and its stated odometry_sigma follows them")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    _camera_args(b)


def _import_mot_parser(sub) -> None:
    """``import-mot``'s arguments (a tracker's boxes, and the camera's pitch, roll, lens)."""
    m = sub.add_parser(
        "import-mot", help="a MOTChallenge track file -> sequence.npz",
        description="Read MOTChallenge rows 'frame, id, bb_left, bb_top, bb_width, bb_height, "
        "conf, x, y, z' (6 to 10 columns, comma or whitespace separated, frames from 1; blank "
        "lines and '#' lines skipped) and write a sequence.npz: frame_ids = every frame from "
        "the first to the last (frames without rows have no box), track_ids = the ids "
        "sorted, boxes = [left, top, left + width, top + height]. State the camera: it is "
        "not in the file.")
    m.add_argument("tracks", type=Path, metavar="TRACKS.txt", help="MOTChallenge track file")
    m.add_argument("--fps", type=float, required=True, metavar="F",
                   help="frames per second of the file's frame numbers (dt = 1 / F, or "
                   "--frame-step / F)")
    m.add_argument("--intrinsics", type=float, nargs=4, required=True,
                   metavar=("FX", "FY", "CX", "CY"), help="pinhole focal lengths and principal "
                   "point in pixels")
    m.add_argument("--image-size", type=int, nargs=2, required=True, metavar=("W", "H"),
                   help="image width and height in pixels")
    m.add_argument("--camera-height", type=float, required=True, metavar="M",
                   help="optical centre height above the ground in metres (the camera is "
                   "assumed level, its optical axis horizontal, unless --pitch says otherwise)")
    m.add_argument("--pitch", type=float, default=0.0, metavar="DEG",
                   help="the camera's optical axis DEG degrees below the horizontal (negative: "
                   "above; up to 30): the boxes are moved to the level camera the estimator "
                   "needs, exactly for a box of a standing person (hybrid_vb.level). Without "
                   "it, 3 deg of pitch at fy = 370 px moves the horizon by 19 px and puts every "
                   "depth wrong; not sure, import level and run 'data check-camera' (default 0)")
    m.add_argument("--roll", type=float, default=0.0, metavar="DEG",
                   help="the camera rolled DEG degrees about its optical axis (positive: the "
                   "image's right side lower; up to 30): undone with --pitch (default 0)")
    m.add_argument("--distortion", type=float, nargs="+", default=None,
                   metavar="K", help="the lens's distortion k1 k2 p1 p2 [k3] (OpenCV's model, "
                   "as a calibration gives it; same intrinsics before and after): the boxes "
                   "are undistorted first (hybrid_vb.undistort), before --pitch / --roll")
    m.add_argument("--fisheye", type=float, nargs="+", default=None, metavar="K",
                   help="instead of --distortion, a fisheye lens's k1 k2 k3 k4 (OpenCV's "
                   "cv2.fisheye model, Kalibr's equidistant)")
    m.add_argument("--attitude", type=Path, default=None, metavar="ATTITUDE.csv",
                   help="instead of --pitch / --roll, each frame's own (an IMU's): rows "
                   "'frame,pitch_deg,roll_deg' with the track file's frame numbers; every "
                   "frame with boxes needs one (hybrid_vb.data.attitude)")
    m.add_argument("--pedestrian-height", type=float, default=1.7, metavar="M",
                   help="assumed pedestrian height in metres (default 1.7)")
    m.add_argument("--min-conf", type=float, default=None, metavar="C",
                   help="drop rows with conf < C (default: keep every row)")
    m.add_argument("--frame-step", type=int, default=1, metavar="K",
                   help="the frame numbers advance by K per sequence frame, e.g. 10 for "
                   "ETH/UCY annotations of 25 fps video (default 1; dt = K / F)")
    m.add_argument("--out", type=Path, required=True, metavar="SEQ.npz",
                   help="sequence.npz to write")


def _add_odometry_parser(sub) -> None:
    """``add-odometry``'s arguments (a carrier's pose log)."""
    o = sub.add_parser(
        "add-odometry", help="a carrier's odometry (TUM pose log) -> a sequence's odometry keys",
        description="Read a TUM trajectory 'timestamp x y z qx qy qz qw' of the camera's "
        "carrier in its ground frame (x forward, y left, z up: a robot's wheel odometry, "
        "ROS base_link in odom; what 'python -m hybrid_vb.export --tum' writes), interpolate "
        "its planar pose [x, y, yaw] at each frame's time (first-frame-time + t * dt on the "
        "log's clock) and write the sequence with FORMAT.md's 'odometry' (the motion of "
        "camera t in the frame of camera t-1, per frame step) and 'odometry_sigma'. Frames "
        "outside the log's time span or across a gap get no reading (a row of NaN).")
    o.add_argument("sequence", type=Path, metavar="SEQ.npz")
    o.add_argument("--tum", type=Path, required=True, metavar="ODOMETRY.tum",
                   help="the pose log (TUM format; '#' lines skipped)")
    o.add_argument("--sigma", type=float, nargs=3, required=True, metavar=("SX", "SY", "SYAW"),
                   help="the readings' per-step noise std [m, m, rad] over one frame step "
                   "of the sequence, as your sensor states it (its slow errors folded in)")
    o.add_argument("--kind", choices=("wheel", "gyro"), default="wheel",
                   help="wheel: full readings [dx, dy, dyaw]; gyro: the turn alone (NaN in "
                   "dx, dy), e.g. a phone's orientation log (default wheel)")
    o.add_argument("--first-frame-time", type=float, default=None, metavar="S",
                   help="the log's time (s) of the sequence's first frame (default: the "
                   "log's first timestamp, a log started with the video). For an import-mot "
                   "file whose first frame number is n (frame_ids[0]) and a log stamped on the "
                   "video's clock from S at its frame 1: S + (n - 1) / fps")
    o.add_argument("--max-gap", type=float, default=1.0, metavar="S",
                   help="no reading across two log samples further apart than S seconds "
                   "(default 1)")
    o.add_argument("--mount", type=float, nargs=3, default=None, metavar=("X", "Y", "YAW"),
                   help="the camera's ground pose in the logged body's frame [m, m, rad] "
                   "(x forward, y left), when the camera is not at the body's origin "
                   "(default: at it)")
    o.add_argument("--out", type=Path, required=True, metavar="OUT.npz",
                   help="sequence.npz to write (may be the input: written atomically)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hybrid_vb.data", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True, title="commands", metavar="COMMAND")

    _build_parser(sub)

    v = sub.add_parser(
        "validate", help="check files against FORMAT.md, and that smooth can run them",
        description="Check each sequence.npz against FORMAT.md (INVALID: what is wrong, by "
        "key), then what smooth (rollout, the shipped model's input rule) will make of it: "
        "UNUSABLE when it would refuse the file (a frame rate it cannot serve, a camera no "
        "image could come from, no usable box), notes for the boxes it drops and a camera "
        "that looks pitched. Exit status 2 when any file is invalid or unusable.")
    v.add_argument("files", nargs="+", type=Path, help="sequence.npz files or folders of them")

    c = sub.add_parser(
        "check-camera", help="what the boxes say about the camera: its pitch, roll, height",
        description="For a level camera a standing person's (feet row - cy) / box height is "
        "camera height / person height at any depth; a camera pitched (or a wrong cy) makes it "
        "drift with depth, a rolled one across the image. Finds the pitch and the roll that "
        "make it least spread and the ratio there, "
        "with bootstrap stds over the tracks, pooled over the files (one camera: same "
        "intrinsics and image size). A sequence of 12 s gives the pitch to about 0.3-0.9 deg; "
        "many files of one camera do better.")
    c.add_argument("files", nargs="+", type=Path, help="sequence.npz files or folders of them "
                   "(one camera)")
    c.add_argument("--bootstrap", type=int, default=100, metavar="B",
                   help="bootstrap draws over the tracks for the stds (default 100, seed 0)")
    c.add_argument("--per-file", action="store_true",
                   help="also each file's own estimate (a file whose camera was mounted "
                   "otherwise stands out), before the pooled one")

    u = sub.add_parser("upsample", help="render built sequences at a k-times higher frame rate",
                       description="Render FACTOR - 1 frames between each pair of frames of "
                       "files written by 'build' (true camera pose interpolated on SE(2), "
                       "positions linearly, boxes projected and, under noisy, noised with fresh "
                       "seeded draws); the source frames keep their boxes exactly. --factor 10 "
                       "turns ETH/UCY's 2.5 Hz into 25 fps.")
    u.add_argument("inputs", nargs="+", type=Path, help="sequence.npz files or folders of them")
    u.add_argument("--factor", type=int, required=True, help="frames per source frame (>= 2)")
    u.add_argument("--out", required=True, type=Path, help="output folder")
    u.add_argument("--seed", type=int, default=0, help="noise seed of the new frames (default: 0)")

    s = sub.add_parser("stats", help="markdown table of sequences, frames, visible pedestrians")
    s.add_argument("--scenes", nargs="+", default=list(TRAIN_SCENES), choices=list(SCENES))
    s.add_argument("--split", default="intra", choices=SPLITS)
    s.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=CONDITIONS)
    s.add_argument("--seed", type=int, default=0, help="noise seed (default: 0)")
    _camera_args(s)

    _import_mot_parser(sub)

    e = sub.add_parser("export-mot", help="a sequence.npz's boxes -> MOTChallenge track file",
                       description="One row 'frame,id,left,top,width,height,1,-1,-1,-1' per "
                       "observed box; frame = frame_ids (t + 1 without them) + --frame-offset.")
    e.add_argument("sequence", type=Path, metavar="SEQ.npz")
    e.add_argument("--out", type=Path, required=True, metavar="TRACKS.txt")
    e.add_argument("--frame-offset", type=int, default=0, metavar="K",
                   help="add K to every frame number (MOT frames start at 1; default: "
                   "0)")

    _add_odometry_parser(sub)
    return p


def _render_config(args, condition: str) -> RenderConfig:
    cam = CameraConfig(image_width=args.image_size[0], image_height=args.image_size[1],
                       hfov_deg=args.fov, camera_height=args.camera_height)
    cam.intrinsics()  # validates the camera
    return RenderConfig(camera=cam, condition=condition,
                        min_frames=getattr(args, "min_frames", 8))


def _file_name(seq) -> str:
    return (f"{seq.scene}_{seq.extras['split']}_{seq.extras['part']}_"
            f"{seq.extras['render_condition']}_obs{seq.observer_id}_f{seq.frame_ids[0]}.npz")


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
    from ..npzio import check_writable

    for part in parts:  # before the rendering, not after it
        check_writable(args.out if args.part else args.out / part, f"--out {args.out}")
    n_seq = n_frames = n_vis = 0
    for part in parts:
        out = args.out if args.part else args.out / part
        total = count_pieces(args.scene, args.split, part, cfg.min_frames)
        bar = tqdm(total=total, desc=f"{args.scene}/{part}", unit="seq",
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
            n_seq += 1
            n_frames += seq.T
            n_vis += int(seq.observed.sum())
        bar.close()
    mean_vis = n_vis / n_frames if n_frames else 0.0
    where = args.out if args.part else f"{args.out}/{{{','.join(parts)}}}"
    print(f"wrote {n_seq} sequences, {n_frames} frames, {mean_vis:.2f} visible pedestrians per "
          f"frame ({args.scene}, {args.split}, {args.condition}) to {where}")
    return 0


def _expand(paths: list[Path]) -> list[Path]:
    out: list[Path] = []
    for p in paths:
        out.extend(sorted(p.glob("*.npz")) if p.is_dir() else [p])
    return out


def cmd_upsample(args) -> int:
    from .upsample import upsample_sequence

    if args.factor < 2:
        raise HybridVBError(f"--factor must be >= 2, got {args.factor}")
    files = _expand(args.inputs)
    if not files:
        raise HybridVBError("no input files")
    from ..npzio import check_distinct

    check_distinct([(f"--out {args.out}: {f.name}", args.out / f.name) for f in files],
                   [(f"the input {f}", f) for f in files])
    for f in files:
        seq = upsample_sequence(load_sequence(f), args.factor, args.seed, where=str(f))
        save_sequence(seq, args.out / f.name)
    print(f"wrote {len(files)} sequences at {args.factor}x the frame rate to {args.out}")
    return 0


def cmd_validate(args) -> int:
    from ..smooth_jobs import smooth_verdict

    bad = 0
    files = _expand(args.files)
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
    if bad:
        print(f"{bad} of {len(files)} files invalid or unusable", file=sys.stderr)
    return 2 if bad else 0


def cmd_check_camera(args) -> int:
    import math

    from .camera_check import MIN_BOXES, MIN_TRACKS, check_camera

    files = _expand(args.files)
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
    if args.per_file:
        for f, q in zip(files, seqs):
            one = check_camera(q, bootstrap=args.bootstrap)
            print(f"{f}: " + ("too few boxes or tracks" if one is None else
                              f"pitch {math.degrees(one.pitch):+.2f} +- "
                              f"{math.degrees(one.pitch_std):.2f} deg (+ = down), roll "
                              f"{math.degrees(one.roll):+.2f} +- "
                              f"{math.degrees(one.roll_std):.2f} deg, camera / "
                              f"pedestrian height {one.ratio:.3f} +- {one.ratio_std:.3f}, "
                              f"{one.n_boxes} boxes"))
    c = check_camera(seqs, bootstrap=args.bootstrap)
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
        flags = " ".join(f for f, on in ((f"--pitch {deg:.1f}", pitched),
                                         (f"--roll {rdeg:.1f}", rolled)) if on)
        live = ", ".join(f for f, on in ((f"pitch={c.pitch:.4f}", pitched),
                                         (f"roll={c.roll:.4f}", rolled)) if on)
        print(f"  -> not level: re-import with {flags} (data import-mot), or "
              f"OnlineEstimator({live}) live")
    else:
        print("  -> consistent with a level camera")
    if abs(c.ratio / said - 1) > max(3 * c.ratio_std / said, 0.05):
        print(f"  -> the heights disagree: a camera at {c.ratio * q.pedestrian_height:.2f} m, "
              f"or people {q.camera_height / c.ratio:.2f} m tall (--camera-height / "
              "--pedestrian-height)")
    return 0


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
                print(rows[-1] if len(rows) == 3 else rows[-1], file=sys.stderr)
    print("\n".join(rows))
    return 0


def cmd_import_mot(args) -> int:
    from ..npzio import check_distinct

    check_distinct([("--out", args.out)], [("the track file read", args.tracks),
                                           ("--attitude", args.attitude)])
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
                            distortion=args.distortion)
    from ..smooth_jobs import smooth_verdict

    # a rate, a camera or boxes smooth will refuse or drop: say so now, not at the first run
    refusal, notes = smooth_verdict(seq, str(args.out))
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
        lost = len(table.frames) - int(seq.observed.sum())  # NaN: beyond the lens model
        levelled = (f", boxes undistorted{levelled}" + (
            f" ({lost} of {len(table.frames)} dropped: beyond where the lens model can be "
            "undone; check the coefficients)" if lost > 0 else ""))
    print(f"imported {args.tracks}: {seq.T} frames ({seq.frame_ids[0]}..{seq.frame_ids[-1]}), "
          f"{seq.N} tracks, {int(seq.observed.sum())} boxes, {table.n_dropped} low-confidence "
          f"rows dropped ({dropped}){levelled}; wrote {args.out}")
    return 0


def cmd_export_mot(args) -> int:
    from ..npzio import check_distinct

    check_distinct([("--out", args.out)], [("the sequence read", args.sequence)])
    seq = load_sequence(args.sequence)
    n = write_mot(seq, args.out, frame_offset=args.frame_offset)
    print(f"wrote {n} boxes of {seq.N} tracks over {seq.T} frames to {args.out}")
    return 0


def cmd_add_odometry(args) -> int:
    from .odometry_import import add_odometry

    had = load_sequence(args.sequence).odometry is not None  # said below: it is replaced
    seq, log, missing = add_odometry(args.sequence, args.tum, args.out, args.sigma,
                                     kind=args.kind, first_frame_time=args.first_frame_time,
                                     max_gap=args.max_gap, mount=args.mount)
    steps = seq.T - 1
    print(f"{args.tum}: {log.t.size} poses over {log.t[-1] - log.t[0]:.2f} s (tilt "
          f"{log.tilt_deg:.1f} deg); {steps - missing} of {steps} frame steps with a "
          f"{args.kind} reading{f', {missing} without' if missing else ''}; wrote {args.out}")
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
