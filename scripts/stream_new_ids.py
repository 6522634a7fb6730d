"""A live stream whose tracker renames every track on every frame: the Students example looped,
each frame's ids new (25 new ids a frame), fed to ``OnlineEstimator.update``. Prints, per block
of frames, the median time per update, the RSS and the slots in use: with slots given back
(hybrid_vb.slot_retire) the time stays flat however many ids were seen (docs/RESULTS.md, Live
use).

    python scripts/stream_new_ids.py --frames 2500            # refine off (the network alone)
    python scripts/stream_new_ids.py --frames 160 --block 40 --refine
    python scripts/stream_new_ids.py --frames 80 --block 40 --refine --same-ids   # a baseline
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from hybrid_vb import OnlineEstimator

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "students_noisy.npz"


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=2500, help="frames fed (default: 2500)")
    p.add_argument("--block", type=int, default=500, help="frames per printed line (500)")
    p.add_argument("--refine", action="store_true", help="refine on (default: off)")
    p.add_argument("--same-ids", action="store_true", help="the walk's own ids (a baseline)")
    a = p.parse_args()
    d = np.load(EXAMPLE, allow_pickle=False)
    K, size = d["intrinsics"], tuple(int(v) for v in d["image_size"])
    h, dt, ids, B = float(d["camera_height"]), float(d["dt"]), d["track_ids"], d["boxes"]
    est = OnlineEstimator(K, size, h, refine=a.refine)
    took = []
    for k in range(a.frames):
        t = k % B.shape[0]
        off = 0 if a.same_ids else 100_000 * k
        boxes = {int(ids[j]) + off: B[t, j] for j in range(len(ids)) if np.isfinite(B[t, j]).all()}
        t0 = time.perf_counter()
        est.update(boxes, k * dt)
        took.append(time.perf_counter() - t0)
        if (k + 1) % a.block == 0:
            print(f"frames {k + 1 - a.block}-{k}: median {1e3 * np.median(took[-a.block:]):.1f} "
                  f"ms, RSS {rss_mb():.1f} MB, slots {est._core.net.N}", flush=True)


if __name__ == "__main__":
    main()
