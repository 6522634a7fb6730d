"""Shared by the batch tests: the shipped model's batch over the first frames of the Students
example (not a test module)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hybrid_vb.estimator import DEFAULT_CHECKPOINT
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.online import OnlineCore
from hybrid_vb.sequence import load_sequence

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def example_batch(cfg, T: int = 20):
    """The :class:`~hybrid_vb.batch.BatchGraph` of ``cfg`` over the first ``T`` frames of
    examples/students_noisy.npz, solved."""
    model, _, _, _ = load_checkpoint(DEFAULT_CHECKPOINT)
    seq = load_sequence(EXAMPLES / "students_noisy.npz")
    core = OnlineCore(model, seq, cfg, smoothed="batch")
    core.reserve(range(seq.N))
    for t in range(T):
        core.step({int(n): seq.boxes[t, n] for n in np.flatnonzero(seq.observed[t])})
    core.finish()
    return core.batch
