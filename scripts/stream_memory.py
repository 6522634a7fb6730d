"""Memory a live stream keeps per track id: students_noisy's 30 frames replayed as a stream of
``--keyframes`` keyframes, its ids renamed on every replay (a tracker that hands out new ids)
or kept; prints the Python heap's growth (tracemalloc) after a warm-up replay, per new id, and
the largest holders. The README's "Live use" figure.

    python scripts/stream_memory.py --keyframes 600
"""

from __future__ import annotations

import argparse
import gc
import tracemalloc
import warnings
from pathlib import Path

import numpy as np

from hybrid_vb import OnlineEstimator
from hybrid_vb.sequence import load_sequence

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "students_noisy.npz"


def feed(est, seq, k: int, renamed: bool, ids: set) -> None:
    """Keyframe ``k`` of the replay: frame ``k mod T`` of ``seq``, ids shifted per replay."""
    rep, t = divmod(k, seq.T)
    off = rep * 100_000 if renamed else 0
    boxes = {int(seq.track_ids[n]) + off: seq.boxes[t, n]
             for n in np.flatnonzero(seq.observed[t])}
    ids.update(boxes)
    est.update(boxes, 0.4 * k)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keyframes", type=int, default=600)
    ap.add_argument("--warmup", type=int, default=150, help="keyframes before the count")
    a = ap.parse_args()
    seq = load_sequence(EXAMPLE)
    warnings.simplefilter("ignore")
    for renamed in (False, True):
        est = OnlineEstimator(seq.intrinsics, seq.image_size, seq.camera_height,
                              seq.pedestrian_height)
        ids: set[int] = set()
        for k in range(a.warmup):
            feed(est, seq, k, renamed, ids)
        gc.collect()
        tracemalloc.start(6)
        before, n0 = tracemalloc.take_snapshot(), len(ids)
        m0 = tracemalloc.get_traced_memory()[0]
        for k in range(a.warmup, a.keyframes):
            feed(est, seq, k, renamed, ids)
        gc.collect()
        grew = tracemalloc.get_traced_memory()[0] - m0
        after = tracemalloc.take_snapshot()
        tracemalloc.stop()
        new = len(ids) - n0
        per = f", {grew / new / 1e3:.2f} kB per new id" if new else ""
        print(f"ids {'renamed every replay' if renamed else 'kept'}: heap +{grew / 1e3:.0f} kB "
              f"over {a.keyframes - a.warmup} keyframes, {new} new ids{per}")
        for st in after.compare_to(before, "lineno")[:3]:
            print(f"  {st.size_diff / 1e3:+.0f} kB  {st.traceback[0]}")


if __name__ == "__main__":
    main()
