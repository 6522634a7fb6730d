"""The argument parser of ``python -m hybrid_vb.data`` (:mod:`hybrid_vb.data.cli` runs the
commands): every command's options and help text."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cli_text import ArgumentParser
from .eth_ucy import HELD_OUT_SCENES, SCENES, TRAIN_SCENES
from .render import CONDITIONS
from .splits import SPLITS

DESCRIPTION = """\
build ego-view sequences from ETH/UCY, bring your own (a tracker's MOT file, a robot's TUM
odometry), validate files, count. 'python -m hybrid_vb.data COMMAND --help' explains each
command.
"""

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
    b.add_argument("--out", required=True, type=Path,
                   help="output folder; files of the same name are overwritten, and other "
                   "sequence files left there (an earlier build's) are warned of")
    b.add_argument("--seed", type=int, default=0, help="noise seed (noisy condition; default: 0)")
    b.add_argument("--observer", type=int, action="append",
                   help="only this observer's pedestrian id (repeatable); an id that no "
                   "part built renders is an error, before anything is rendered")
    b.add_argument("--min-frames", type=int, default=8,
                   help="shortest sequence written, frames (default: 8)")
    b.add_argument("--clip-boxes", action="store_true",
                   help="clip every box to the image as a detector reports it (a near "
                   "person's box cut at the border; render_clip_to_image in the file). By "
                   "default a box reaches past the border whole, as the shipped models were "
                   "trained on; smooth makes a cut box whole again (docs/RESULTS.md, 'A box "
                   "the bottom border cut, made whole')")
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
    m.add_argument("--frame-offset", type=int, default=0, metavar="K",
                   help="added to every frame number first: 1 for a file numbered from 0 "
                   "(MOT frames count from 1; default 0)")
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
        "outside the log's time span or across a gap get no reading (a row of NaN). A "
        "quaternion whose norm is off 1 by more than 1e-3 (a wrong column, not rounding) is "
        "refused, naming its line.")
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
                   "log's first timestamp, as for the TUM files export writes). An "
                   "import-mot file starts at its first box, MOT frame n (frame_ids[0]): for a "
                   "log stamped S at the video's frame 1, give S + (n - 1) / fps (the command "
                   "says so when n > 1)")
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
    p = ArgumentParser(prog="python -m hybrid_vb.data", description=DESCRIPTION,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True, title="commands", metavar="COMMAND")

    _build_parser(sub)

    v = sub.add_parser(
        "validate", help="check files against FORMAT.md, and that smooth can run them",
        description="Check each sequence.npz against FORMAT.md (INVALID: what is wrong, by "
        "key), then what smooth (rollout, the shipped model's input rule) will make of it: "
        "UNUSABLE when it would refuse the file (a frame rate it cannot serve, a camera no "
        "image could come from, no usable box), notes for the boxes it drops and a camera "
        "that looks pitched. Exit status 2 when any file is invalid or unusable, or a "
        "folder holds no .npz file (EMPTY).")
    v.add_argument("files", nargs="+", type=Path, help="sequence.npz files or folders of them "
                   "(a folder's *.result.npz files are left out, as smooth leaves them)")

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
                   "(one camera; a folder's *.result.npz files are left out)")
    c.add_argument("--bootstrap", type=int, default=100, metavar="B",
                   help="bootstrap draws over the tracks for the stds (default 100, seed 0)")
    c.add_argument("--per-file", action="store_true",
                   help="also each file's own estimate (a file whose camera was mounted "
                   "otherwise stands out), before the pooled one")
    c.add_argument("--quiet", action="store_true",
                   help="no progress bar (stderr, over the bootstrap draws, about 0.1 s each)")

    u = sub.add_parser("upsample", help="render built sequences at a k-times higher frame rate",
                       description="Render FACTOR - 1 frames between each pair of frames of "
                       "files written by 'build' (true camera pose interpolated on SE(2), "
                       "positions linearly, boxes projected and, under noisy, noised with fresh "
                       "seeded draws); the source frames keep their boxes exactly, and each "
                       "odometry reading is split into FACTOR equal sub-steps that compose to "
                       "it (sigma / sqrt(FACTOR) each). --factor 10 turns ETH/UCY's 2.5 Hz "
                       "into 25 fps.")
    u.add_argument("inputs", nargs="+", type=Path, help="sequence.npz files or folders of them "
                   "(a folder's *.result.npz files are left out)")
    u.add_argument("--factor", type=int, required=True, help="frames per source frame (>= 2)")
    u.add_argument("--out", required=True, type=Path, help="output folder")
    u.add_argument("--seed", type=int, default=0, help="noise seed of the new frames (default: 0)")

    s = sub.add_parser("stats", help="markdown table of sequences, frames, visible pedestrians",
                       description="Render every part of each scene (as 'build' would, nothing "
                       "written) and print one markdown row per scene, part and condition: "
                       "sequences, frames, and mean visible pedestrians per frame (rows also "
                       "on stderr as they come).")
    s.add_argument("--scenes", nargs="+", default=list(TRAIN_SCENES), choices=list(SCENES),
                   metavar="SCENE", help=f"scenes to count ({', '.join(SCENES)}; default: "
                   f"{' '.join(TRAIN_SCENES)})")
    s.add_argument("--split", default="intra", choices=SPLITS,
                   help="intra or cross (DESIGN.md's data protocol; default: intra)")
    s.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=CONDITIONS,
                   metavar="CONDITION", help=f"box conditions ({', '.join(CONDITIONS)}; "
                   "default: all)")
    s.add_argument("--seed", type=int, default=0, help="noise seed (default: 0)")
    _camera_args(s)

    _import_mot_parser(sub)

    e = sub.add_parser("export-mot", help="a sequence.npz's boxes -> MOTChallenge track file",
                       description="One row 'frame,id,left,top,width,height,1,-1,-1,-1' per "
                       "observed box; frame = frame_ids (t + 1 without them) + --frame-offset.")
    e.add_argument("sequence", type=Path, metavar="SEQ.npz", help="the sequence.npz to export")
    e.add_argument("--out", type=Path, required=True, metavar="TRACKS.txt",
                   help="the MOT track file to write (atomically)")
    e.add_argument("--frame-offset", type=int, default=0, metavar="K",
                   help="add K to every frame number (MOT frames start at 1; default: "
                   "0)")

    _add_odometry_parser(sub)
    return p
