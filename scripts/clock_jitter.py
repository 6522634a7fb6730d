"""The live stream's keyframe clock (hybrid_vb/clock.py) on a 2.5 Hz stream with jitter: each
frame's stamp ``0.4 k + U(-j, j)`` (seeded, the first at 0), per jitter ``j`` the mean and most
steps lost of ``--steps`` (keyframes short of one per frame) and the keyframes taken late, over
``--draws`` draws (docs/RESULTS.md, "Live use").

    python scripts/clock_jitter.py --draws 200
"""

from __future__ import annotations

import argparse

import numpy as np

from hybrid_vb.clock import KeyframeClock


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--draws", type=int, default=200)
    ap.add_argument("--steps", type=int, default=16)
    ap.add_argument("--jitter", type=float, nargs="+", default=[0.01, 0.03, 0.05, 0.08])
    a = ap.parse_args()
    print("| jitter [s] | steps lost (mean, most) | keyframes late (mean) |\n|---:|---|---:|")
    for j in a.jitter:
        lost, late = [], []
        for seed in range(a.draws):
            rng = np.random.default_rng(seed)
            stamps = 0.4 * np.arange(a.steps) + np.r_[0.0, rng.uniform(-j, j, a.steps - 1)]
            clock, keys, n_late = KeyframeClock(), 0, 0
            for s in stamps:
                tick = clock.decide(float(s))
                clock.commit(float(s), tick)
                keys += tick.keyframe
                n_late += tick.late
            lost.append(a.steps - keys)
            late.append(n_late)
        print(f"| {j:g} | {np.mean(lost):.2f}, {max(lost)} | {np.mean(late):.2f} |")


if __name__ == "__main__":
    main()
