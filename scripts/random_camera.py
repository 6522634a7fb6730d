"""Print one random camera ``WIDTH HEIGHT HFOV_DEG HEIGHT_M`` for the held-out checks, drawn
from ``numpy.random.default_rng([SEED, I])`` (one of four image sizes, HFOV 60-130 deg,
height 0.8-2.2 m).

    python scripts/random_camera.py SEED I
"""

import sys

import numpy as np

from hybrid_vb.data.render import IMAGE_SIZES as SIZES

if __name__ == "__main__":
    seed, i = (int(v) for v in sys.argv[1:3])
    r = np.random.default_rng([seed, i])
    w, h = SIZES[int(r.integers(len(SIZES)))]
    print(w, h, round(float(r.uniform(60, 130)), 1), round(float(r.uniform(0.8, 2.2)), 2))
