"""Val-only probe: does the network keep walking when the camera's carrier stands still? (The
third held-out draw's long Zara 2 walks diverge that way, docs/RESULTS.md, "The default on the
third draw".) For each checkpoint, the network alone's rollout (refine-off, as ``smooth
--refine off``) of the val sequences; each step of the true camera is "standing" below 0.05 m
(per 0.4 s), else walking. Prints the share of standing steps, the mean estimated step length
on standing and on walking steps, and the camera error dt of the sequences that stand on at
least half their steps, against the others.

    python scripts/standing_probe.py --cameras 16 --seed 7 \
        hybrid_vb/checkpoints/vb_r_all_noisy.pt hybrid_vb/checkpoints/vb_i_all_noisy.pt

Val parts of the three training scenes, noisy, rollout; chooses nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import val_sequences  # noqa: E402

from hybrid_vb.metrics import gt_in_first_camera  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.model.rollout import rollout_sequences  # noqa: E402

STANDING_M = 0.05  # m per step: below it the true camera stands


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--seed", type=int, default=7)
    a = p.parse_args()
    seqs, _, _ = val_sequences(a.cameras, a.seed)
    truth = [gt_in_first_camera(s)[0] for s in seqs]
    steps = [np.linalg.norm(np.diff(c[:, :2], axis=0), axis=1) for c in truth]
    still = [s < STANDING_M for s in steps]
    n_steps = sum(len(s) for s in steps)
    n_still = sum(int(s.sum()) for s in still)
    mostly = np.array([s.mean() >= 0.5 for s in still])
    print(f"{len(seqs)} val sequences, {a.cameras} cameras (seed {a.seed}), noisy, rollout: "
          f"{n_still} of {n_steps} true steps standing (< {STANDING_M} m), {mostly.sum()} "
          f"sequences standing on half their steps or more")
    print("| network alone | mean step, standing [m] | mean step, walking [m] (truth "
          f"{np.concatenate([s[~w] for s, w in zip(steps, still)]).mean():.3f}) | dt, mostly "
          "standing sequences [m] | dt, the others [m] |")
    print("|---|---:|---:|---:|---:|")
    for path in a.checkpoints:
        model, tcfg, _, _ = load_checkpoint(path)
        out = rollout_sequences(model, seqs, tcfg.smooth_states)
        est = [np.linalg.norm(np.diff(o["camera"][:, :2], axis=0), axis=1) for o in out]
        on_still = np.concatenate([e[w] for e, w in zip(est, still)])
        on_walk = np.concatenate([e[~w] for e, w in zip(est, still)])
        dt = [np.linalg.norm(o["camera"][1:, :2] - c[1:, :2], axis=1) for o, c in zip(out, truth)]
        dt_m = np.concatenate([d for d, m in zip(dt, mostly) if m]) if mostly.any() else []
        dt_o = np.concatenate([d for d, m in zip(dt, mostly) if not m])
        print(f"| {Path(path).name} | {on_still.mean():.3f} | {on_walk.mean():.3f} | "
              f"{np.mean(dt_m) if len(dt_m) else float('nan'):.3f} | {dt_o.mean():.3f} |")


if __name__ == "__main__":
    main()
