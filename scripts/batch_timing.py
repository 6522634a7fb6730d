"""Where the time of ``smooth --estimate batch`` goes on one sequence: the online run (which
feeds the batch graph), the one batch solve, ``gtsam.Marginals`` and the per-frame reads.

    python scripts/batch_timing.py SEQ.npz
"""

from __future__ import annotations

import sys
import time

import gtsam
import numpy as np
import torch

from hybrid_vb.estimator import DEFAULT_CHECKPOINT
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.online import OnlineCore
from hybrid_vb.sequence import load_sequence
from hybrid_vb.smoother import SmootherConfig

if __name__ == "__main__":
    torch.set_num_threads(1)
    seq = load_sequence(sys.argv[1])
    model, _, calib, _ = load_checkpoint(DEFAULT_CHECKPOINT)
    core = OnlineCore(model, seq, SmootherConfig.from_dict(calib["smoother"]), smoothed="batch")
    core.reserve(range(seq.N))
    t0 = time.perf_counter()
    for t in range(seq.T):
        core.step({int(n): seq.boxes[t, n] for n in np.flatnonzero(seq.observed[t])})
    t1 = time.perf_counter()
    sm = core.batch.sm
    sm.optimize()
    t2 = time.perf_counter()
    gtsam.Marginals(sm.graph(), sm.values)
    t3 = time.perf_counter()
    for f in sm.frames():
        sm.estimate(f)
    t4 = time.perf_counter()
    print(f"{seq.T} frames, {seq.N} tracks, {len(sm.factors)} factors, {sm.values.size()} "
          f"variables: online run {t1 - t0:.1f} s, batch solve {t2 - t1:.1f} s "
          f"({sm.iterations} Gauss-Newton iterations), Marginals {t3 - t2:.2f} s, reads of "
          f"every frame {t4 - t3:.2f} s")
