"""Multiply one learned-prior scale of a checkpoint's stored smoother calibration (a choice
made on val after ``python -m hybrid_vb.calibration``) and record it in the report.

    python scripts/scale_calibration.py hybrid_vb/checkpoints/vb_r_all_noisy.pt vel_scale 4 \
        --why "val, 16 random cameras, seeds 7 and 8: dt x0.974 / x0.973"

The shipped rollout model's velocity factors were loosened x4 this way (docs/RESULTS.md,
"The smoother's settings on many random cameras"), its out-of-view tracks' priors x10
(``unseen_scale``, "Per-track covariances relative to the camera"), and its reprojection
moved to the boxes' bottom centres with the pixel noise x1.2 (``--reproject foot``,
"Reprojection through the feet"):

    python scripts/scale_calibration.py CKPT pixel_sigma 1.2 --reproject foot --why "..."

and the yaw drift of a step with a wheel / gyroscope reading set (``--set``, rad per step):

    python scripts/scale_calibration.py CKPT odometry_yaw_drift_sigma 0.0025 --set --why "..."

or the pedestrians' constant-velocity prior tightened (``accel_sigma``, m per step^2):

    python scripts/scale_calibration.py COPY accel_sigma 0.5 --why "..."
    python scripts/scale_calibration.py COPY odometry_accel_sigma 0.197 --set --why "..."

or the relative-position priors held against the current camera (``--rel-anchor current``):

    python scripts/scale_calibration.py COPY vel_scale 4 --rel-anchor current --why "..."

or the batch's covariances taken from its graph with a walking drift (``--batch-drift walk``;
docs/RESULTS.md, "The drift held in the graph as a walking velocity"), one field per call:

    python scripts/scale_calibration.py COPY batch_drift_walk 0.05 --set --batch-drift walk \
        --why "..."

or Huber's kernel put on the batch's constant-velocity factors (``batch_accel_huber``, the
value ``SIGMA,K,PASSES``: base std in m per step^2, threshold in sigmas, reweighting passes;
``hybrid_vb/robust_cv.py``):

    python scripts/scale_calibration.py COPY batch_accel_huber 0.025,1.5,2 --set --why "..."
"""

from __future__ import annotations

import argparse

from hybrid_vb.model.checkpoint import load_checkpoint, save_checkpoint
from hybrid_vb.smoother import SmootherConfig

SCALES = ("ego_scale", "rel_scale", "vel_scale", "unseen_scale", "pixel_sigma", "rel_seen_scale",
          "accel_sigma", "rel_unseen_scale")
#: fields set to a value (``--set``) rather than multiplied: the yaw drift per step of a reading,
#: the batch's widening of tracks out of view per frame from their nearest box, the batch's
#: walking drift in its covariance graph (with ``--batch-drift walk``), the range term of a
#: seen track's covariances (px), the constant-velocity prior's std with full odometry, the
#: batch's own seen scale and range term, the window's read-out scales with full odometry
SETTABLE = ("odometry_yaw_drift_sigma", "gyro_yaw_drift_sigma", "batch_unseen_sigma",
            "batch_drift_sigma", "batch_drift_walk", "batch_drift_speed_scale",
            "batch_drift_walk_floor", "rel_range_px", "odometry_accel_sigma",
            "batch_accel_huber", "batch_rel_seen_scale", "batch_rel_range_px",
            "odometry_rel_seen_scale", "odometry_rel_unseen_scale")


def parse_value(field: str, text: str):
    """The value of ``field`` given on the command line: ``SIGMA,K,PASSES`` for
    ``batch_accel_huber`` (each > 0, PASSES a whole number), else one number."""
    if field != "batch_accel_huber":
        return float(text)
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError("batch_accel_huber takes SIGMA,K,PASSES, e.g. 0.025,1.5,2")
    try:
        sigma, k, passes = (float(x) for x in parts)
    except ValueError:
        raise ValueError(
            f"batch_accel_huber takes three numbers SIGMA,K,PASSES, got {text}") from None
    if not (sigma > 0 and k > 0 and passes >= 1 and passes == int(passes)):
        raise ValueError(f"batch_accel_huber needs SIGMA, K > 0 and whole PASSES >= 1, got {text}")
    return (sigma, k, int(passes))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("field", choices=SCALES + SETTABLE)
    p.add_argument("factor", help="the factor (or with --set the new value; "
                   "batch_accel_huber: SIGMA,K,PASSES)")
    p.add_argument("--set", action="store_true",
                   help=f"set the field to this value ({', '.join(SETTABLE)} only)")
    p.add_argument("--reproject", choices=("centre", "foot"), default=None,
                   help="also set the point of a box the reprojection factors use")
    p.add_argument("--batch-drift", choices=("ramp", "graph", "walk"), default=None,
                   help="also set where the batch's covariances take the drift from")
    p.add_argument("--walk-clock", choices=("steps", "network"), default=None,
                   help="also set the clock of the walking drift (batch_drift_walk_clock)")
    p.add_argument("--rel-anchor", choices=("previous", "current"), default=None,
                   help="also set the camera the relative-position priors are held against")
    p.add_argument("--range-world", choices=("yes", "no"), default=None,
                   help="also set whether the range term goes into the world covariances too "
                   "(rel_range_world; no: the relative ones only)")
    p.add_argument("--why", required=True, help="the evidence, stored in the report")
    a = p.parse_args()
    try:
        a.factor = parse_value(a.field, a.factor)
    except ValueError as exc:
        p.error(str(exc) if a.field == "batch_accel_huber" else f"factor: not a number: {a.factor}")
    if not (isinstance(a.factor, tuple) or a.factor > 0):
        p.error("factor must be > 0")
    if a.set != (a.field in SETTABLE):
        p.error(f"--set goes with {', '.join(SETTABLE)}, and those need it")
    model, tcfg, calib, meta = load_checkpoint(a.checkpoint)
    if "smoother" not in calib:
        p.error(f"{a.checkpoint} carries no smoother calibration")
    sm = dict(calib["smoother"])
    old = sm.get(a.field, getattr(SmootherConfig(), a.field))  # a field newer than the file
    if a.set:
        sm[a.field] = a.factor
    else:
        sm[a.field] = (tuple(a.factor * x for x in old) if isinstance(old, (tuple, list))
                       else a.factor * old)
    entry = {"field": a.field, "factor": None if a.set else a.factor, "before": old,
             "after": sm[a.field], "why": a.why}
    if a.reproject:
        entry["reproject"] = {"before": sm.get("reproject", "centre"), "after": a.reproject}
        sm["reproject"] = a.reproject
    if a.batch_drift:
        entry["batch_drift"] = {"before": sm.get("batch_drift", "ramp"), "after": a.batch_drift}
        sm["batch_drift"] = a.batch_drift
    if a.walk_clock:
        entry["batch_drift_walk_clock"] = {"before": sm.get("batch_drift_walk_clock", "steps"),
                                           "after": a.walk_clock}
        sm["batch_drift_walk_clock"] = a.walk_clock
    if a.rel_anchor:
        entry["rel_anchor"] = {"before": sm.get("rel_anchor", "previous"), "after": a.rel_anchor}
        sm["rel_anchor"] = a.rel_anchor
    if a.range_world:
        entry["rel_range_world"] = {"before": sm.get("rel_range_world", True),
                                    "after": a.range_world == "yes"}
        sm["rel_range_world"] = a.range_world == "yes"
    report = dict(calib.get("report", {}))
    report.setdefault("after_calibration", []).append(entry)
    save_checkpoint(a.checkpoint, model, tcfg, calibration={**calib, "smoother": sm,
                                                             "report": report}, meta=meta)
    print(f"{a.checkpoint}: {a.field} {old} -> {sm[a.field]}"
          + (f", reproject {entry['reproject']['before']} -> {a.reproject}" if a.reproject
             else "")
          + (f", batch_drift {entry['batch_drift']['before']} -> {a.batch_drift}"
             if a.batch_drift else "")
          + (f", batch_drift_walk_clock -> {a.walk_clock}" if a.walk_clock else "")
          + (f", rel_anchor -> {a.rel_anchor}" if a.rel_anchor else ""))


if __name__ == "__main__":
    main()
