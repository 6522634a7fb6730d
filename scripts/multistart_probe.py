"""Val-only probe: the batch solved from several hypotheses of the common motion.

Boxes are blind to one velocity shared by the camera and everyone, and the batch's
absolute-motion prior (factors/speed_prior.py) is a max-mixture: Gauss-Newton from the online
values lands in the mode nearest them. Here the batch graph is solved from K starts, the
online values with the whole walk's common motion scaled by s (every camera step's
translation times s, its turn kept; every track kept where it is relative to its frame's
camera, so no box moves), and the start whose optimum has the lowest negative log-likelihood
wins (the graph error plus the speed prior's mode constants, which ``graph.error`` leaves out:
standing ``-log w + log(2 pi sigma_s^2)``, walking ``-log(1 - w) + log(2 pi |v| sigma_w
sqrt(2 pi))``). Rows: each single start, the lowest-cost pick, and an oracle (per sequence the
start with the lowest dt: not a method, the headroom).

    python scripts/multistart_probe.py --cameras 16 --seed 7 --jobs 2

val parts of the three training scenes, noisy, rollout, the shipped model and calibration.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gtsam
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import print_per_camera, val_sequences  # noqa: E402

import hybrid_vb.smoother as smoother_mod  # noqa: E402
from factors import speed_prior as sp  # noqa: E402
from hybrid_vb import parallel  # noqa: E402
from hybrid_vb.batch import BatchGraph  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.metrics import error_terms, ratio_interval, summarize  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.model.rollout import rollout_sequences  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402
from hybrid_vb.smoother_base import SmootherFailure, pkey, xkey  # noqa: E402

_SPEED: list = []  # (kind, k0, k1, prior) of every speed factor made in this process's run
_STARTS: tuple = (1.0,)
_LOG: list = []  # per solve: [(s, cost, iterations)]
_ORIG_SOLVE = BatchGraph.solve


def _record(kind, make):
    def made(k0, k1, prior):
        _SPEED.append((kind, k0, k1, prior))
        return make(k0, k1, prior)
    return made


def mode_constant(v: np.ndarray, prior: sp.SpeedPrior) -> float:
    """The chosen mode's negative log-likelihood minus ``0.5 |e|^2`` at step ``v`` (2,)."""
    e = sp.speed_error(v, prior)[0]
    return min(sp.mode_costs(v, prior)) - 0.5 * float(e @ e)


def nll(sm) -> float:
    """The batch graph's error at its values plus the speed factors' mode constants."""
    v = sm.values
    total = sm.graph().error(v)
    for kind, k0, k1, prior in _SPEED:
        if not (v.exists(k0) and v.exists(k1)):
            continue
        if kind == "point":
            step = v.atPoint2(k1) - v.atPoint2(k0)
        else:
            d = v.atPose2(k0).between(v.atPose2(k1))
            step = np.array([d.x(), d.y()])
        total += mode_constant(np.asarray(step, float), prior)
    return float(total)


def rescaled(v0: gtsam.Values, sm, s: float) -> gtsam.Values:
    """``v0`` with the common motion scaled by ``s`` (camera steps' translations times s, turns
    kept, tracks kept relative to their frame's camera); every other value as it is."""
    v = gtsam.Values(v0)
    if s == 1.0:
        return v
    frames = sm.frames()
    new = {frames[0]: v0.atPose2(xkey(frames[0]))}
    for a, b in zip(frames[:-1], frames[1:]):
        d = v0.atPose2(xkey(a)).between(v0.atPose2(xkey(b)))
        new[b] = new[a].compose(gtsam.Pose2(s * d.x(), s * d.y(), d.theta()))
    for t in frames:
        old = v0.atPose2(xkey(t))
        v.update(xkey(t), new[t])
        for n in sm.tracks[t]:
            k = pkey(t, n)
            v.update(k, new[t].transformFrom(old.transformTo(v0.atPoint2(k))))
    return v


def multistart_solve(self):
    sm = self.sm
    if self.failed is not None or len(_STARTS) == 1 and _STARTS[0] == 1.0:
        return _ORIG_SOLVE(self)
    v0 = gtsam.Values(sm.values)
    best, log = None, []
    for s in _STARTS:
        sm.values = rescaled(v0, sm, s)
        sm._marginals = None
        try:
            sm.optimize()
        except SmootherFailure:
            log.append((s, float("nan"), 0))
            continue
        c = nll(sm)
        log.append((s, c, sm.iterations))
        if best is None or c < best[0]:
            best = (c, gtsam.Values(sm.values))
    sm.values = best[1] if best is not None else v0
    sm._marginals = None
    _LOG.append(log)
    return _ORIG_SOLVE(self)


def _install():
    smoother_mod.make_point_speed_factor = _record("point", sp.make_point_speed_factor)
    smoother_mod.make_camera_speed_factor = _record("camera", sp.make_camera_speed_factor)
    BatchGraph.solve = multistart_solve


def _setup(model, smooth, seqs, calib):
    torch.set_num_threads(1)
    _install()
    return {"model": model, "smooth": smooth, "seqs": seqs, "cfg": calib}


def _task(state, task):
    global _STARTS
    name, starts, i = task
    seq = state["seqs"][i]
    _STARTS = tuple(starts)
    _SPEED.clear()
    _LOG.clear()
    run = run_rollout(state["model"], seq, SmootherConfig.from_dict(state["cfg"]),
                      state["smooth"], batch=True)
    terms = error_terms(seq, run.smoothed_camera, run.smoothed_positions, "rollout",
                        run.smoothed_positions_cov, run.smoothed_camera_cov)
    return name, terms, (_LOG[0] if _LOG else [])


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    p.add_argument("--starts", type=float, nargs="+", default=[0.0, 0.5, 0.75, 1.25, 1.5])
    p.add_argument("--no-singles", action="store_true",
                   help="only today and the lowest-cost pick (no oracle)")
    p.add_argument("--limit", type=int, default=0, help="only this many sequences (smoke)")
    a = p.parse_args()
    torch.set_num_threads(1)
    model, tcfg, calib, _ = load_checkpoint(a.checkpoint)
    seqs, cam_of, cams = val_sequences(a.cameras, a.seed)
    if a.limit:  # a smoke run: every k-th sequence
        keep = np.arange(0, len(seqs), max(1, len(seqs) // a.limit))[:a.limit]
        seqs, cam_of = [seqs[i] for i in keep], cam_of[keep]
    allstarts = sorted(set([1.0] + list(a.starts)))
    variants = {"today": (1.0,), "lowest-cost start": tuple(allstarts)}
    if not a.no_singles:
        variants.update({f"start x{s:g}": (s,) for s in a.starts})
    res = {"refine-off": [error_terms(s, r["camera"], r["positions"], "rollout",
                                      r["positions_cov"], r.get("camera_cov"))
                          for s, r in zip(seqs, rollout_sequences(model, seqs,
                                                                  tcfg.smooth_states))]}
    tasks = [(k, v, i) for k, v in variants.items() for i in range(len(seqs))]
    logs = [None] * len(seqs)
    got: dict[str, list] = {k: [None] * len(seqs) for k in variants}
    for j, out in parallel.run(_task, tasks, a.jobs, setup=_setup,
                               setup_args=(model, tcfg.smooth_states, seqs, calib["smoother"])):
        if isinstance(out, parallel.TaskFailure):
            raise SystemExit(f"task {tasks[j]}: {out.message}")
        name, terms, log = out
        got[name][tasks[j][2]] = terms
        if name == "lowest-cost start":
            logs[tasks[j][2]] = log
    res.update(got)
    singles = [k for k in variants if k.startswith("start x")] + ["today"]
    if not a.no_singles:
        res["oracle (lowest dt start)"] = [
            min((res[k][i] for k in singles), key=lambda t: summarize([t])["dt"])
            for i in range(len(seqs))]
    print(f"{len(seqs)} val sequences (seed {a.seed}), {len(cams)} random cameras; starts "
          f"{allstarts}; dx / dt / in95 pooled, then dx / dt per camera")
    print_per_camera(res, cam_of, len(cams))
    print("\nratio to refine-off and to today's batch (95 % paired bootstrap over sequences):")
    for name, terms in res.items():
        if name == "refine-off":
            continue
        cells = [f"{key} {r:.3f} [{lo:.3f}, {hi:.3f}]" for ref in ("refine-off", "today")
                 for key in ("dx", "dt")
                 for r, lo, hi in [ratio_interval(terms, res[ref], key)]]
        print(f"| {name} | off: " + " ".join(cells[:2]) + " | today: " + " ".join(cells[2:])
              + " |")
    picks = [min(lg, key=lambda r: r[1] if np.isfinite(r[1]) else np.inf)[0]
             for lg in logs if lg]
    vals, counts = np.unique(picks, return_counts=True)
    print("\nlowest-cost start chosen: " + ", ".join(f"x{v:g}: {c}" for v, c in
                                                     zip(vals, counts)))
    gaps = [sorted(r[1] for r in lg if np.isfinite(r[1])) for lg in logs if lg]
    gaps = [g[1] - g[0] for g in gaps if len(g) > 1]
    if gaps:
        print(f"cost gap best to second: median {np.median(gaps):.2f}, "
              f"{np.mean(np.array(gaps) < 1):.2f} of the sequences under 1 nat")


if __name__ == "__main__":
    main()
