"""``smooth --odometry-ramps`` fixed, yaw and scaled on written results: per held-out scene
and pooled, the in95 of the positions, of the camera's position and of its yaw with the
odometry's drift ramps scaled by each file's stated sigma (SmootherConfig.odometry_ramp_ratio),
fixed, and only the yaw's scaled, one of them as written and the others from it (each
result's ``drift_variance`` / ``yaw_drift_variance``, what its covariances carry, times or
over the factor squared).
Nothing is re-estimated: the ramps only widen covariances. Each result says how it was written
(its ``odometry_ramps``); ``--written`` for results older than that key (session 22's
held-out runs were written scaled).

    python scripts/ramp_heldout.py runs/ramp_rough --written scaled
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


def factors(seq) -> tuple[float, float]:
    """(position, yaw) factors of ``--odometry-ramps scaled`` over fixed for ``seq``."""
    return SmootherConfig().with_odometry_ramps("scaled").odometry_ramp_ratio(seq.odometry_sigma)


def rescaled_ramps(pos_cov, cam_cov, drift_var, yaw_drift_var, f: float, g: float):
    """Copies of ``pos_cov`` (T, N, 2, 2) and ``cam_cov`` (T, 3, 3) whose drift ramps
    (``drift_var`` (T,) per axis on every position, ``yaw_drift_var`` (T,) on the yaw, what
    they carry) are times ``f`` and ``g`` (stds): ``f^2 - 1`` and ``g^2 - 1`` of them added."""
    pos_cov, cam_cov = pos_cov.copy(), cam_cov.copy()
    add = (f * f - 1.0) * np.asarray(drift_var, dtype=np.float64)
    pos_cov += add[:, None, None, None] * np.eye(2)
    cam_cov[:, :2, :2] += add[:, None, None] * np.eye(2)
    cam_cov[:, 2, 2] += (g * g - 1.0) * np.asarray(yaw_drift_var, dtype=np.float64)
    return pos_cov, cam_cov


def terms(seq, res, written: str, want: str):
    """Error terms of ``res`` with its ramps as ``want`` ("fixed" / "yaw" / "scaled"), written
    as ``written``."""
    fs, gs = factors(seq)
    # each choice's factors over fixed: (position, yaw)
    over = {"fixed": (1.0, 1.0), "yaw": (1.0, gs), "scaled": (fs, gs)}
    pcov, ccov = rescaled_ramps(res.positions_cov, res.camera_cov, res.extras["drift_variance"],
                                res.extras["yaw_drift_variance"],
                                over[want][0] / over[written][0],
                                over[want][1] / over[written][1])
    return error_terms(seq, res.camera, res.positions, "rollout", pcov, ccov)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", help="scripts/odometry_check.sh's folder (SCENE/seq, SCENE/res)")
    p.add_argument("--written", choices=("fixed", "yaw", "scaled"), default=None,
                   help="how results without an 'odometry_ramps' key were written")
    a = p.parse_args()
    rows: dict[str, dict[str, list]] = {}
    for s in SCENES:
        files = sorted(glob.glob(os.path.join(a.out, s, "seq", "*.npz")))
        if not files:
            continue
        rows[s] = {"scaled": [], "fixed": [], "yaw": []}
        for f in files:
            seq = load_sequence(f)
            res = load_result(os.path.join(a.out, s, "res",
                                           os.path.basename(f)[:-4] + ".result.npz"))
            written = str(res.extras.get("odometry_ramps", a.written))
            if written not in ("fixed", "yaw", "scaled"):
                p.error(f"{f}: its result does not say how its ramps were written; "
                        "give --written")
            for want in rows[s]:
                rows[s][want].append(terms(seq, res, written, want))
    f, g = factors(seq)
    print(f"factors (position, yaw) on the last file: {f:.3f}, {g:.3f}")
    print("| scene (files) | in95 scaled / fixed | camera in95 | yaw in95 scaled / fixed / "
          "yaw-only | dx | dt |")
    print("|---|---|---|---|---:|---:|")
    pooled = {"scaled": [], "fixed": [], "yaw": []}
    for s, r in [*rows.items(), ("pooled", None)]:
        if r is None:
            r = pooled
        else:
            for u in r:
                pooled[u] += r[u]
        m, o, y = summarize(r["scaled"]), summarize(r["fixed"]), summarize(r["yaw"])
        print(f"| {s} ({len(r['scaled'])}) | {m['in95']:.3f} / {o['in95']:.3f} | "
              f"{m['camera_in95']:.3f} / {o['camera_in95']:.3f} | "
              f"{m['yaw_in95']:.3f} / {o['yaw_in95']:.3f} / {y['yaw_in95']:.3f} | "
              f"{m['dx']:.3f} | {m['dt']:.3f} |")


if __name__ == "__main__":
    main()
