"""The odometry ramps' scaling (SmootherConfig.odometry_ramp_ratio) on written results: per
held-out scene and pooled, the in95 of the positions, of the camera's position and of its yaw
as written (the ramps scaled by each file's stated sigma) and with the ramps put back to the
unscaled ones (each result's ``drift_variance`` / ``yaw_drift_variance``, what its
covariances carry, divided by the factor squared). Nothing is re-estimated: the ramps only
widen covariances.

    python scripts/ramp_heldout.py runs/ramp_rough      # an odometry_check.sh output folder
"""

from __future__ import annotations

import argparse
import glob
import os

import numpy as np

from hybrid_vb.metrics import error_terms, summarize
from hybrid_vb.sequence import load_result, load_sequence
from hybrid_vb.smoother import SmootherConfig

SCENES = ("zara1", "zara2", "zara3", "students001", "uni_examples")


def terms(seq, res, unscale: bool):
    pcov, ccov = res.positions_cov.copy(), res.camera_cov.copy()
    if unscale:
        f, g = SmootherConfig().odometry_ramp_ratio(seq.odometry_sigma)
        d = np.asarray(res.extras["drift_variance"], dtype=np.float64)
        dy = np.asarray(res.extras["yaw_drift_variance"], dtype=np.float64)
        add = (1.0 / f ** 2 - 1.0) * d
        pcov += add[:, None, None, None] * np.eye(2)
        ccov[:, :2, :2] += add[:, None, None] * np.eye(2)
        ccov[:, 2, 2] += (1.0 / g ** 2 - 1.0) * dy
    return error_terms(seq, res.camera, res.positions, "rollout", pcov, ccov)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", help="scripts/odometry_check.sh's folder (SCENE/seq, SCENE/res)")
    a = p.parse_args()
    rows: dict[str, dict[bool, list]] = {}
    for s in SCENES:
        files = sorted(glob.glob(os.path.join(a.out, s, "seq", "*.npz")))
        if not files:
            continue
        rows[s] = {True: [], False: []}
        for f in files:
            seq = load_sequence(f)
            res = load_result(os.path.join(a.out, s, "res",
                                           os.path.basename(f)[:-4] + ".result.npz"))
            for u in (False, True):
                rows[s][u].append(terms(seq, res, u))
    f, g = SmootherConfig().odometry_ramp_ratio(seq.odometry_sigma)
    print(f"factors (position, yaw) on the last file: {f:.3f}, {g:.3f}")
    print("| scene (files) | in95 scaled / unscaled | camera in95 | yaw in95 | dx | dt |")
    print("|---|---|---|---|---:|---:|")
    pooled = {True: [], False: []}
    for s, r in [*rows.items(), ("pooled", None)]:
        if r is None:
            r = pooled
        else:
            for u in r:
                pooled[u] += r[u]
        m, o = summarize(r[False]), summarize(r[True])
        print(f"| {s} ({len(r[False])}) | {m['in95']:.3f} / {o['in95']:.3f} | "
              f"{m['camera_in95']:.3f} / {o['camera_in95']:.3f} | "
              f"{m['yaw_in95']:.3f} / {o['yaw_in95']:.3f} | {m['dx']:.3f} | {m['dt']:.3f} |")


if __name__ == "__main__":
    main()
