"""Where one refine-on frame of the window smoother goes (the bench's latency rows split by
part): ``python -m hybrid_vb.bench``'s synthetic sequence (N pedestrians in view, window W),
rolled out with the shipped checkpoint, the smoother's parts timed by wrapping them. Prints ms
per frame of each part (the frames after the window has filled), medians over the repeats.

    python scripts/update_breakdown.py                 # N = 30, window 10, 4 repeats
    python scripts/update_breakdown.py --peds 15 --window 5
    python scripts/update_breakdown.py --factors   # also: one linearize / error split by kind

``--factors`` keeps the window as it stands when frame ``--at`` is optimised and times, 30
times each (medians), ``linearize`` and ``error`` of its live factors (Python CustomFactors)
and of its frozen ``LinearContainerFactor``s apart, and what building one ``JacobianFactor``
per live factor from numpy arrays costs (the floor of any vectorised linearisation that still
hands gtsam one factor per measurement).

The optimiser's parts (``linearize``, ``eliminateMultifrontal``, the two ``error`` calls, the
solve) are timed in a copy of ``SolveMixin.optimize`` with the same steps; its damped fallback is
left out (a bench frame never takes it). The timers add a little; the bench's own update +
covariances figure is printed beside the sum for comparison.
"""

from __future__ import annotations

import argparse
import collections
import time

import gtsam
import numpy as np
import torch

import hybrid_vb.smoother as smm
import hybrid_vb.smoother_solve as ss
import hybrid_vb.smoother_window as sw
from hybrid_vb.bench import synthetic_sequence
from hybrid_vb.hybrid import run_rollout
from hybrid_vb.smooth import Estimator
from hybrid_vb.smoother import SmootherConfig

T: dict[str, list[float]] = collections.defaultdict(list)


class _Timer:
    def __init__(self, key: str):
        self.key = key

    def __enter__(self):
        self.t0 = time.perf_counter()

    def __exit__(self, *exc):
        T[self.key].append(time.perf_counter() - self.t0)


def _optimize(self) -> float:
    """SolveMixin.optimize's Gauss-Newton steps, each part timed (no damped fallback)."""
    with _Timer("graph()"):
        g = self.graph()
    v = self.values
    keys = self.newest_keys()
    with _Timer("error, before and after"):
        g.error(v)
    with _Timer("linearize"):
        gfg = g.linearize(v)
    with _Timer("ordering"):
        ordering = gtsam.Ordering.ColamdConstrainedLastGaussianFactorGraph(gfg, keys)
    for it in range(self.cfg.max_iters):
        with _Timer("eliminateMultifrontal"):
            bt = gfg.eliminateMultifrontal(ordering)
        self._bt, self._bt_keys = bt, keys
        with _Timer("solve + retract"):
            delta = bt.optimize()
            v = v.retract(delta)
        self.iterations = it + 1
        self.last_step = ss._max_abs(delta)
        if self.last_step < self.cfg.step_tol or it + 1 == self.cfg.max_iters:
            break
        with _Timer("linearize"):
            gfg = g.linearize(v)
    with _Timer("error, before and after"):
        err = g.error(v)
    self.values = v
    return err


def _wrap(owner, name: str, key: str) -> None:
    f = getattr(owner, name)

    def timed(*a, **k):
        with _Timer(key):
            return f(*a, **k)

    setattr(owner, name, timed)


def _median_ms(fn, n: int = 30) -> float:
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts))


def factor_split(est, seq, cfg, at: int) -> None:
    """Time one linearize / error of the window at frame ``at``, split by factor kind."""
    snap = {}
    orig = ss.SolveMixin.optimize

    def keep(self):
        snap["n"] = snap.get("n", 0) + 1
        if snap["n"] == at:
            snap["factors"] = [(f.factor, f.live) for f in self.factors]
            snap["values"] = gtsam.Values(self.values)
        return orig(self)

    ss.SolveMixin.optimize = keep
    try:
        run_rollout(est.model, seq, cfg, est.train_cfg.smooth_states)
    finally:
        ss.SolveMixin.optimize = orig
    v = snap["values"]
    groups: dict[str, gtsam.NonlinearFactorGraph] = collections.defaultdict(
        gtsam.NonlinearFactorGraph)
    for fac, live in snap["factors"]:
        groups[type(fac).__name__ + (", live" if live else "")].add(fac)
    print(f"the window at frame {at} ({len(snap['factors'])} factors, {v.size()} variables; "
          "ms, medians of 30)")
    for k, g in sorted(groups.items()):
        lin = _median_ms(lambda g=g: g.linearize(v))
        err = _median_ms(lambda g=g: g.error(v))
        print(f"  {k:30s} {g.size():5d} factors: linearize {lin:5.2f}, error {err:5.2f}")
    n_live = sum(live for _, live in snap["factors"])
    rng = np.random.default_rng(0)
    A1, A2, b = rng.normal(size=(n_live, 2, 3)), rng.normal(size=(n_live, 2, 2)), \
        rng.normal(size=(n_live, 2))
    unit = gtsam.noiseModel.Unit.Create(2)
    x, pts = gtsam.symbol("x", 1), [gtsam.symbol("p", i) for i in range(n_live)]

    def build():
        gfg = gtsam.GaussianFactorGraph()
        for i in range(n_live):
            gfg.push_back(gtsam.JacobianFactor(x, A1[i], pts[i], A2[i], b[i], unit))

    print(f"  building {n_live} JacobianFactors from numpy: {_median_ms(build):5.2f}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--peds", type=int, default=30, help="pedestrians in view (default: 30)")
    p.add_argument("--window", type=int, default=10, help="smoother window (default: 10)")
    p.add_argument("--frames", type=int, default=60,
                   help="frames timed after the window has filled (default: 60)")
    p.add_argument("--repeats", type=int, default=4, help="rollouts, medians (default: 4)")
    p.add_argument("--factors", action="store_true",
                   help="also time one linearize / error of the window split by factor kind")
    p.add_argument("--at", type=int, default=50,
                   help="--factors: the frame whose window is timed (default: 50)")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    if a.factors:
        est = Estimator()
        seq = synthetic_sequence(a.peds, a.frames + a.window + 1, seed=a.peds)
        factor_split(est, seq, SmootherConfig(**{**est.smoother_cfg.to_dict(),
                                                 "window": a.window}), a.at)
    ss.SolveMixin.optimize = _optimize
    _wrap(ss.SolveMixin, "estimate", "covariance read-out")
    _wrap(sw.WindowMixin, "freeze", "freeze")
    _wrap(sw.WindowMixin, "marginalize_before", "marginalisation")
    _wrap(smm.WindowSmoother, "add_frame", "add_frame")
    est = Estimator()
    seq = synthetic_sequence(a.peds, a.frames + a.window + 1, seed=a.peds)  # as bench.latency
    cfg = SmootherConfig(**{**est.smoother_cfg.to_dict(), "window": a.window})
    warm = a.window + 1
    per_part: dict[str, list[float]] = collections.defaultdict(list)
    bench_ms = []
    for _ in range(a.repeats):
        T.clear()
        marks = []

        def progress(t, marks=marks):
            marks.append({k: len(v) for k, v in T.items()})

        run = run_rollout(est.model, seq, cfg, est.train_cfg.smooth_states, progress=progress)
        start = marks[warm - 1] if len(marks) >= warm else {}
        n = seq.T - warm
        for k, v in T.items():
            per_part[k].append(1e3 * sum(v[start.get(k, 0):]) / n)
        tot = run.timing["smoother_ms"][warm:] + run.timing["covariance_ms"][warm:]
        bench_ms.append(float(np.median(tot)))
    print(f"N = {a.peds}, window {a.window}, {seq.T - warm} frames timed, {a.repeats} repeats "
          "(ms per frame, medians)")
    rows = sorted(per_part.items(), key=lambda kv: -np.median(kv[1]))
    for k, v in rows:
        print(f"  {k:28s} {np.median(v):6.2f}")
    print(f"  {'sum of the parts':28s} {sum(np.median(v) for _, v in rows):6.2f}")
    print(f"  {'bench: update + covariances':28s} {np.median(bench_ms):6.2f} (median frame)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
