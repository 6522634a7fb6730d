"""Pick the shipped examples/ sequences from the test parts (reproducible: same seed, same
rule). Run: python scripts/make_examples.py

``python scripts/make_examples.py wheel`` writes only ``examples/students_wheel.npz``: the
Students example with simulated wheel odometry (``hybrid_vb.data.odometry``, its default
parameters, seed 0; every parameter and the drawn scale and yaw bias are stored in the file),
and ``examples/students_wheel.tum``; ``wheel-log`` writes only the latter: the same wheel as a
pose log (TUM, the carrier's ground frame), its readings dead-reckoned from the first frame,
timestamps ``t * dt``: what ``python -m hybrid_vb.data add-odometry`` reads back into the
readings. ``pitched`` writes only ``examples/students_25fps_pitch4.mot.txt``: the MOT example's
boxes as the same camera pitched 4 deg down would draw them (``hybrid_vb.level.pitch_boxes``),
for ``data check-camera`` and ``import-mot --pitch`` to find and undo."""

import sys
from pathlib import Path

import numpy as np

from hybrid_vb.data.render import RenderConfig, render_scene
from hybrid_vb.sequence import save_sequence

OUT = Path(__file__).resolve().parents[1] / "examples"
PICKS = [("hotel", "ideal", 25), ("students", "noisy", 30), ("eth", "noisy", 25)]


def score(seq):
    path = np.linalg.norm(np.diff(seq.gt_camera[:, :2], axis=0), axis=1).sum()
    return seq.observed.sum(1).mean() * min(path, 15.0)



def wheel_example():
    from hybrid_vb.data.odometry import OdometryConfig, with_odometry
    from hybrid_vb.sequence import load_sequence

    seq = with_odometry(load_sequence(OUT / "students_noisy.npz"), OdometryConfig("wheel"), 0)
    path = save_sequence(seq, OUT / "students_wheel.npz")
    print(f"{path}: scale {float(seq.extras['odometry_drawn_scale']):.4f}, yaw bias "
          f"{float(seq.extras['odometry_drawn_yaw_bias']):+.5f} rad per step")
    wheel_log()


def wheel_log():
    import math

    from hybrid_vb.npzio import write_text_atomic
    from hybrid_vb.odometry import dead_reckoning
    from hybrid_vb.sequence import load_sequence

    seq = load_sequence(OUT / "students_wheel.npz")
    poses = dead_reckoning(seq.odometry)
    lines = ["# students_wheel.npz's simulated wheel odometry as a pose log: timestamp x y z qx "
             "qy qz qw (ground frame: x forward, y left, z up)"]
    for t, (x, y, yaw) in enumerate(poses):
        v = (t * seq.dt, x, y, 0.0, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
        lines.append(" ".join(repr(float(a)) for a in v))
    path = OUT / "students_wheel.tum"
    write_text_atomic(path, "\n".join(lines) + "\n")
    print(f"{path}: {len(poses)} poses, stated sigma {seq.odometry_sigma.tolist()}")


def pitched():
    from hybrid_vb.data.mot import camera_intrinsics, mot_to_sequence, read_mot
    from hybrid_vb.level import pitch_boxes
    from hybrid_vb.npzio import write_text_atomic

    src = OUT / "students_25fps.mot.txt"
    K = camera_intrinsics(369.50, 369.50, 640, 360)  # the README's import-mot camera
    seq = mot_to_sequence(read_mot(src), fps=25, intrinsics=K, image_size=(1280, 720),
                          camera_height=1.6)
    tilted = pitch_boxes(seq.boxes, K, np.radians(4.0))
    rows = [f"{seq.frame_ids[t]},{seq.track_ids[n]},{b[0]:.3f},{b[1]:.3f},{b[2] - b[0]:.3f},"
            f"{b[3] - b[1]:.3f},1,-1,-1,-1\n"  # to 0.001 px
            for t, n in np.argwhere(np.isfinite(tilted).all(-1)) for b in [tilted[t, n]]]
    text, n = "".join(rows), len(rows)
    head = ("# MOTChallenge rows (frame, id, bb_left, bb_top, bb_width, bb_height, conf, x, y, "
            "z) at 25 fps:\n# students_25fps.mot.txt's walk seen by the same camera pitched 4 deg "
            "down\n# (scripts/make_examples.py pitched). Camera: --intrinsics 369.50 369.50 640 "
            "360 --image-size 1280 720 --camera-height 1.6\n")
    path = OUT / "students_25fps_pitch4.mot.txt"
    write_text_atomic(path, head + text)
    print(f"{path}: {n} boxes, 4 deg down")


if sys.argv[1:] == ["pitched"]:
    pitched()
    sys.exit(0)
if sys.argv[1:] == ["wheel"]:
    wheel_example()
    sys.exit(0)
if sys.argv[1:] == ["wheel-log"]:
    wheel_log()
    sys.exit(0)
for scene, cond, min_t in PICKS:
    seqs = [s for s in render_scene(scene, "intra", "test", RenderConfig(condition=cond), seed=0)
            if s.T >= min_t and s.N >= 4]
    best = max(seqs, key=score)
    T = min(best.T, 40)
    best.boxes, best.gt_camera, best.gt_positions = (best.boxes[:T], best.gt_camera[:T],
                                                     best.gt_positions[:T])
    best.frame_ids = best.frame_ids[:T]
    keep = best.observed.any(0)
    best.boxes, best.gt_positions = best.boxes[:, keep], best.gt_positions[:, keep]
    best.track_ids = best.track_ids[keep]
    best.extras["gt_heights"] = best.extras["gt_heights"][keep]
    path = save_sequence(best, OUT / f"{scene}_{cond}.npz")
    print(f"{path}: T={best.T}, N={best.N}, observer {best.observer_id}, "
          f"{path.stat().st_size / 1024:.0f} KiB")
