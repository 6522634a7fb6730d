"""The batch's stationary pass (hybrid_vb/stationary.py): the window line's speed, the
zero-velocity factor, and which steps a real batch solve holds still."""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest
from batch_runs import example_batch  # tests/batch_runs.py

from hybrid_vb.estimator import DEFAULT_CHECKPOINT
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.smoother import SmootherConfig, pkey
from hybrid_vb.stationary import hold_still, window_speed


def test_window_speed_is_the_least_squares_slope_norm():
    rng = np.random.default_rng(5)
    for _ in range(20):
        f = np.sort(rng.choice(30, size=rng.integers(3, 12), replace=False))
        p = rng.normal(size=(len(f), 2))
        slope = [np.polyfit(f, p[:, k], 1)[0] for k in range(2)]
        assert window_speed(f, p) == pytest.approx(np.hypot(*slope), rel=1e-10)
    f = np.array([2, 3, 5, 9])
    line = np.array([1.0, -2.0]) + np.outer(f, [0.03, 0.04])  # 0.05 m per step, exactly
    assert window_speed(f, line) == pytest.approx(0.05, abs=1e-12)


def test_hold_still_adds_a_zero_velocity_factor_of_the_given_std():
    class Holder:  # what hold_still needs of a smoother: a factor list
        def __init__(self):
            self.added = []

        def _add(self, factor, frames, live=True):
            self.added.append((factor, frames, live))

    h = Holder()
    hold_still(h, [(3, 1)], 0.02)
    (factor, frames, live), = h.added
    assert frames == (3, 4) and live is False
    v = gtsam.Values()
    v.insert(pkey(3, 1), np.array([1.0, 2.0]))
    v.insert(pkey(4, 1), np.array([1.03, 1.96]))
    assert factor.error(v) == pytest.approx(0.5 * (0.03 ** 2 + 0.04 ** 2) / 0.02 ** 2)
    with pytest.raises(ValueError, match="batch_stationary's sigma"):
        hold_still(h, [(3, 1)], 0.0)


def test_stationary_pass_holds_exactly_the_slow_window_steps_of_the_first_solve():
    """The steps flagged are those an independent recomputation (numpy polyfit over each
    track's box frames within w of the step) finds slower than the threshold at the
    first solve's values; each gets one BetweenFactorPoint2; the second solve shortens them."""
    cfg = SmootherConfig.from_dict(load_checkpoint(DEFAULT_CHECKPOINT)[2]["smoother"])
    w, speed = 4, 0.08
    first = example_batch(cfg)
    held = example_batch(replace(cfg, batch_stationary=(w, speed, 0.01)))
    sm0 = first.sm
    want = []
    for n, seen in sm0.box_frames().items():
        seen = np.asarray(seen)
        for t in range(seen[0], seen[-1]):
            if not (sm0.has_node(t, n) and sm0.has_node(t + 1, n)):
                continue
            f = seen[(seen >= t - w) & (seen <= t + 1 + w)]
            if len(f) < 3:
                continue
            p = np.array([sm0.values.atPoint2(pkey(int(k), n)) for k in f])
            if np.hypot(*[np.polyfit(f, p[:, k], 1)[0] for k in range(2)]) < speed:
                want.append((t, n))
    assert len(want) > 0
    assert held.stationary_steps == len(want)
    between = [f.factor for f in held.sm.factors
               if isinstance(f.factor, gtsam.BetweenFactorPoint2)]
    assert sorted(tuple(f.keys()) for f in between) == sorted(
        (pkey(t, n), pkey(t + 1, n)) for t, n in want)

    def step(sm, t, n):
        return np.linalg.norm(sm.values.atPoint2(pkey(t + 1, n)) - sm.values.atPoint2(pkey(t, n)))

    assert np.mean([step(held.sm, t, n) for t, n in want]) < np.mean(
        [step(sm0, t, n) for t, n in want])
    held.solve()  # a second solve adds nothing more
    assert sum(isinstance(f.factor, gtsam.BetweenFactorPoint2) for f in held.sm.factors) == len(
        want)


def test_full_odometry_takes_its_own_stationary_pass():
    cfg = SmootherConfig()
    assert cfg.odometry_batch_stationary is None  # off by default (docs/RESULTS.md)
    assert cfg.with_full_odometry().batch_stationary is None
    on = replace(cfg, odometry_batch_stationary=[8, 0.02, 0.01])  # as a checkpoint stores it
    assert on.batch_stationary is None
    assert on.with_full_odometry().batch_stationary == (8, 0.02, 0.01)
