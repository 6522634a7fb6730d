"""What an unstated (or misstated) camera pitch costs: a sequence with ground truth, its boxes
as a camera pitched by each DEG would see them (:func:`hybrid_vb.level.pitch_boxes`, exact for
standing people), estimated as if level (``smooth FILE``'s default: rollout, batch), and
levelled again with the pitch known (``--pitch DEG``: the level estimate back).

    python scripts/pitch_sensitivity.py examples/students_noisy.npz --degrees -2 -1 0 1 2 3 5
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np

from hybrid_vb.estimator import Estimator, default_checkpoint
from hybrid_vb.level import level_boxes, pitch_boxes
from hybrid_vb.metrics import error_terms, summarize
from hybrid_vb.sequence import load_sequence


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sequence")
    p.add_argument("--degrees", type=float, nargs="+", default=[-2, -1, 0, 1, 2, 3, 5])
    a = p.parse_args()
    np.seterr(all="ignore")
    seq = load_sequence(a.sequence)
    est = Estimator(default_checkpoint("rollout"))

    def score(s):
        res, _, _ = est.run(s, "rollout", True, estimate="batch", where=a.sequence)
        m = summarize([error_terms(seq, res.camera, res.positions, "rollout",
                                   res.positions_cov)])
        return m["dx"], m["dt"], m["in95"], int(res.extras["dropped_boxes"].sum())

    print(f"{a.sequence}: rollout, batch; dx / dt in metres (pedestrians / camera)")
    print("| pitch [deg] | read as level: dx / dt, in95, boxes dropped | levelled "
          "(--pitch): dx / dt |")
    print("|---:|---|---|")
    for deg in a.degrees:
        rad = math.radians(deg)
        pitched = pitch_boxes(seq.boxes, seq.intrinsics, rad)
        dx, dt, in95, dropped = score(replace(seq, boxes=pitched))
        ldx, ldt, _, _ = score(replace(seq, boxes=level_boxes(pitched, seq.intrinsics, rad)))
        print(f"| {deg:g} | {dx:.3f} / {dt:.3f}, {in95:.3f}, {dropped} | {ldx:.3f} / "
              f"{ldt:.3f} |", flush=True)


if __name__ == "__main__":
    main()
