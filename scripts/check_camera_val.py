"""How often a level camera's file reads as pitched (``data check-camera``'s fit, no
bootstrap): the val parts of the training scenes rendered with K random cameras (noisy boxes),
the share of files beyond each threshold; what ``smooth``'s warning threshold
(``smooth_jobs.PITCH_WARN_DEG``) was chosen from.

    python scripts/check_camera_val.py --cameras 16 --seed 7
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from hybrid_vb.data.camera_check import check_camera
from hybrid_vb.data.eth_ucy import TRAIN_SCENES
from hybrid_vb.data.render import RenderConfig, random_cameras, render_scene


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--seed", type=int, default=7)
    a = p.parse_args()
    pitch = []
    for cam in random_cameras(a.cameras, a.seed):
        for scene in TRAIN_SCENES:
            cfg = RenderConfig(condition="noisy", camera=cam)
            for seq in render_scene(scene, "intra", "val", cfg, seed=0):
                c = check_camera(seq, bootstrap=0)
                if c is not None:
                    pitch.append(math.degrees(c.pitch))
    pitch = np.abs(np.array(pitch))
    print(f"{pitch.size} val files of {a.cameras} random level cameras (seed {a.seed}, noisy): "
          f"|pitch| read off the boxes, median {np.median(pitch):.2f} deg, largest "
          f"{pitch.max():.2f}")
    for th in (1.0, 1.5, 2.0, 2.5, 3.0, 4.0):
        print(f"  beyond {th:g} deg: {(pitch > th).sum()} ({(pitch > th).mean():.2%})")


if __name__ == "__main__":
    main()
