"""``python -m hybrid_vb.bench --only-inputs``: what it costs to make a camera's boxes those of
a level pinhole (:mod:`hybrid_vb.level`, :mod:`hybrid_vb.undistort`), per frame of N boxes:
the median and p95 over repeated calls, one thread, the boxes of people 2-15 m away seen by
the default camera through each correction."""

from __future__ import annotations

import time

import numpy as np

from . import geometry as geo
from .data.render import CameraConfig
from .level import level_boxes, pitch_boxes
from .undistort import distort_boxes, fisheye, undistort_boxes

#: (row name, the forward model that makes the recorded boxes, the correction timed)
CASES = (
    ("pitch 5 deg (closed form)", lambda b, K: pitch_boxes(b, K, 0.087),
     lambda b, K: level_boxes(b, K, 0.087)),
    ("pitch 5 deg, roll 3 deg (Newton)", lambda b, K: pitch_boxes(b, K, 0.087, 0.052),
     lambda b, K: level_boxes(b, K, 0.087, 0.052)),
    ("lens k1 = -0.1 (Newton)", lambda b, K: distort_boxes(b, K, [-0.1, 0.0025, 0, 0, 0]),
     lambda b, K: undistort_boxes(b, K, [-0.1, 0.0025, 0, 0, 0])),
    ("fisheye k1 = -0.01 (Newton)", lambda b, K: distort_boxes(b, K, fisheye([-0.01, 0, 0, 0])),
     lambda b, K: undistort_boxes(b, K, fisheye([-0.01, 0, 0, 0]))),
)


def input_corrections(n_boxes=(5, 15, 30), repeats: int = 50, seed: int = 0) -> list[dict]:
    """Rows ``{"case", "n", "median_ms", "p95_ms"}``: each correction of :data:`CASES` on ``n``
    boxes, ``repeats`` timed calls (seeded boxes)."""
    K = CameraConfig().intrinsics()
    rng = np.random.default_rng(seed)
    rows = []
    for name, forward, correct in CASES:
        for n in n_boxes:
            ground = np.c_[rng.uniform(2, 15, n), rng.uniform(-4, 4, n)]
            recorded = forward(geo.box_from_ground(ground, 1.7, 0.5, 1.6, K), K)
            correct(recorded, K)  # warm
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                correct(recorded, K)
                times.append(1e3 * (time.perf_counter() - t0))
            rows.append({"case": name, "n": n, "median_ms": float(np.median(times)),
                         "p95_ms": float(np.percentile(times, 95))})
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| correction | N boxes | ms per frame (median / p95) |", "|---|---:|---:|"]
    lines += [f"| {r['case']} | {r['n']} | {r['median_ms']:.2f} / {r['p95_ms']:.2f} |"
              for r in rows]
    return "\n".join(lines)
