"""What an unstated lens distortion costs: a sequence with ground truth, its boxes as a camera
with each lens would draw them (:func:`hybrid_vb.undistort.distort_boxes`: the bounding box of
a standing person's curved outline), estimated as if a pinhole (``smooth FILE``'s default:
rollout, batch), and undistorted again with the lens known (``import-mot --distortion``).

    python scripts/lens_sensitivity.py examples/students_noisy.npz --k1 -0.05 -0.1 -0.2
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from hybrid_vb.estimator import Estimator, default_checkpoint
from hybrid_vb.metrics import error_terms, summarize
from hybrid_vb.sequence import load_sequence
from hybrid_vb.undistort import distort_boxes, max_valid_radius, undistort_boxes


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sequence")
    p.add_argument("--k1", type=float, nargs="+", default=[-0.05, -0.1, -0.2],
                   help="radial k1 of each lens (k2 = k1^2 / 4, no tangential part)")
    a = p.parse_args()
    np.seterr(all="ignore")
    seq = load_sequence(a.sequence)
    est = Estimator(default_checkpoint("rollout"))

    def score(boxes):
        s = replace(seq, boxes=boxes)
        res, _, _ = est.run(s, "rollout", True, estimate="batch", where=a.sequence)
        m = summarize([error_terms(seq, res.camera, res.positions, "rollout",
                                   res.positions_cov)])
        return m["dx"], m["dt"], m["in95"]

    print(f"{a.sequence}: rollout, batch; dx / dt in metres (pedestrians / camera)")
    print("| lens k1, k2 | box sides moved (boxes inside the image), median / 95th pct px | "
          "read as a pinhole: dx / dt, in95 | "
          "undistorted (--distortion): dx / dt |")
    print("|---|---|---|---|")
    K, (W, H) = seq.intrinsics, seq.image_size
    corner = float(np.hypot(max(K[0, 2], W - K[0, 2]) / K[0, 0],
                            max(K[1, 2], H - K[1, 2]) / K[1, 1]))
    for k1 in a.k1:
        d = [k1, k1 * k1 / 4, 0.0, 0.0, 0.0]
        if max_valid_radius(d) <= corner:
            print(f"| {k1:g}, {d[1]:g} | not a lens for this image: the model folds back at "
                  f"r = {max_valid_radius(d):.2f}, inside the corners' {corner:.2f} | | |")
            continue
        raw = distort_boxes(seq.boxes, seq.intrinsics, d)
        inside = ((seq.boxes[..., 0] >= 0) & (seq.boxes[..., 2] <= W) & (seq.boxes[..., 1] >= 0)
                  & (seq.boxes[..., 3] <= H))
        moved = np.abs(raw - seq.boxes)[inside]
        dx, dt, in95 = score(raw)
        udx, udt, _ = score(undistort_boxes(raw, seq.intrinsics, d))
        print(f"| {k1:g}, {d[1]:g} | {np.median(moved):.1f} / {np.percentile(moved, 95):.1f} | "
              f"{dx:.3f} / "
              f"{dt:.3f}, {in95:.3f} | {udx:.3f} / {udt:.3f} |", flush=True)


if __name__ == "__main__":
    main()
