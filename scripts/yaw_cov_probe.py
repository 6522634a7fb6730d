"""Val-only: how honest is the camera's yaw covariance, and which drift term would make it so.

The camera's yaw error of a rollout integrates every step's yaw error; the graph's marginal
counts those errors as independent and nothing like the position's drift ramp widens it. This
runs the hybrid (online and batch, today's smoother) on the val parts of the three training
scenes with K random cameras (absmotion_probe's draw), keeps per frame t >= 1 the yaw error, the
yaw variance the result reports, t and the clocks below, and fits on the pooled entries each
candidate term added to the yaw variance (the sigma for pooled yaw in95 = 0.95), then prints
the per-camera in95 under each fit (lowest, highest, mean distance to 0.95) and by time band:

- ``scale``: ``var x k``;
- ``walk``: ``var + t sigma^2`` (an independent error per step the graph did not count);
- ``bias``: ``var + (t sigma)^2`` (a yaw rate error that persists);
- ``network walk``: ``var + sigma^2 Q_t``, ``Q_t`` the network's own yaw variances summed
  over the steps 1..t;
- ``network bias``: ``var + (sigma Y_t)^2``, ``Y_t`` the network's yaw stds summed (the
  position ramp's rule for the yaw);

    python scripts/yaw_cov_probe.py --cameras 16 --seed 7 [--jobs 2]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import val_sequences  # noqa: E402

from hybrid_vb import geometry as geo  # noqa: E402
from hybrid_vb import parallel  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.metrics import CHI2_95_1DOF, gt_in_first_camera  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402

FORMS = ("scale", "walk", "bias", "network walk", "network bias")


def _setup(ckpt, seqs):
    torch.set_num_threads(1)
    model, tcfg, calib, _ = load_checkpoint(ckpt)
    return {"model": model, "smooth": tcfg.smooth_states, "seqs": seqs,
            "cfg": SmootherConfig.from_dict(calib["smoother"])}


def _task(state, task):
    i, batch = task
    seq = state["seqs"][i]
    yaw_var = np.zeros(seq.T)

    def on_prediction(t, pred):
        yaw_var[t] = float(pred.ego_cov[2, 2])

    run = run_rollout(state["model"], seq, state["cfg"], state["smooth"],
                      on_prediction=on_prediction, batch=batch)
    cam, cov = ((run.smoothed_camera, run.smoothed_camera_cov) if batch else
                (run.camera, run.camera_cov))
    gt, _ = gt_in_first_camera(seq)
    e = geo.wrap_angle(cam[1:, 2] - gt[1:, 2])
    return {"e": e, "var": cov[1:, 2, 2], "t": np.arange(1, seq.T, dtype=float),
            "Q": np.cumsum(yaw_var)[1:], "Y": np.cumsum(np.sqrt(yaw_var))[1:]}


def added(form: str, d: dict, sigma: float) -> np.ndarray:
    """The yaw variance of each entry under ``form`` with ``sigma``."""
    v = d["var"]
    if form == "scale":
        return v * sigma
    if form == "walk":
        return v + d["t"] * sigma**2
    if form == "bias":
        return v + (d["t"] * sigma) ** 2
    if form == "network walk":
        return v + d["Q"] * sigma**2
    return v + (d["Y"] * sigma) ** 2


def in95(d: dict, form: str | None, sigma: float = 0.0) -> float:
    v = d["var"] if form is None else added(form, d, sigma)
    ok = np.isfinite(d["e"]) & np.isfinite(v) & (v > 0)
    return float(np.mean(d["e"][ok] ** 2 / v[ok] <= CHI2_95_1DOF)) if ok.any() else np.nan


def fit(d: dict, form: str, target: float = 0.95) -> float:
    lo, hi = np.log(1e-6), np.log(1e3)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if in95(d, form, float(np.exp(mid))) < target else (lo, mid)
    return float(np.exp(hi))


def cat(parts: list[dict], mask=None) -> dict:
    d = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return d if mask is None else {k: v[mask(d)] for k, v in d.items()}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--kinds", nargs="+", default=["online", "batch"],
                   choices=("online", "batch"))
    p.add_argument("--apply", nargs=2, action="append", default=[], metavar=("FORM", "SIGMA"),
                   help="also score this form with this sigma (e.g. one fitted on other "
                   "cameras)")
    a = p.parse_args()
    torch.set_num_threads(1)
    seqs, cam_of, cams = val_sequences(a.cameras, a.seed)
    tasks = [(i, kind == "batch") for kind in a.kinds for i in range(len(seqs))]
    got = {}
    for j, out in parallel.run(_task, tasks, a.jobs, setup=_setup,
                               setup_args=(a.checkpoint, seqs)):
        if isinstance(out, parallel.TaskFailure):
            raise SystemExit(f"task {tasks[j]}: {out.message}")
        got[tasks[j]] = out
    print(f"{len(seqs)} val sequences, {len(cams)} random cameras, seed {a.seed}; yaw in95 "
          "pooled | per camera lowest / highest / mean distance to 0.95 | frames 1-10 / "
          "11-30 / > 30")
    for kind in a.kinds:
        parts = [got[(i, kind == "batch")] for i in range(len(seqs))]
        pooled = cat(parts)
        fits = [(None, 0.0)] + [(f, fit(pooled, f)) for f in FORMS]
        fits += [(f, float(s)) for f, s in a.apply]
        for form, sigma in fits:
            per = np.array([in95(cat([parts[i] for i in np.flatnonzero(cam_of == c)]), form,
                                 sigma) for c in range(len(cams))])
            bands = [in95(cat(parts, lambda d, lo=lo, hi=hi: (d["t"] >= lo) & (d["t"] <= hi)),
                          form, sigma) for lo, hi in ((1, 10), (11, 30), (31, 1e9))]
            name = "as reported" if form is None else f"{form} {sigma:.4g}"
            print(f"| {kind} | {name} | {in95(pooled, form, sigma):.3f} | {per.min():.3f} / "
                  f"{per.max():.3f} / {np.abs(per - 0.95).mean():.3f} | "
                  + " / ".join(f"{b:.3f}" for b in bands) + " |")


if __name__ == "__main__":
    main()
