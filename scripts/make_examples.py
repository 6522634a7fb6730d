"""Pick the shipped examples/ sequences from the test parts (reproducible: same seed, same
rule). Run: python scripts/make_examples.py

``python scripts/make_examples.py wheel`` writes only ``examples/students_wheel.npz``: the
Students example with simulated wheel odometry (``hybrid_vb.data.odometry``, its default
parameters, seed 0; every parameter and the drawn scale and yaw bias are stored in the file)."""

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


if sys.argv[1:] == ["wheel"]:
    wheel_example()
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
