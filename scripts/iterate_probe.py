"""Val-only probe: the batch estimate iterated. Pass 1 is what ``smooth`` does (the online run
feeds the network, the batch solves the whole graph); pass k + 1 re-runs the network with its
input state of every frame taken from pass k's batch solution (camera pose, its last step,
the tracks' positions and velocities; ``--alpha`` blends it with the online state) and solves
the batch graph of those predictions. Prints dx / dt / in95 per pass with the paired-bootstrap
ratio to pass 1 and to refine-off, and on how many cameras each is below pass 1.

    python scripts/iterate_probe.py --cameras 16 --seed 7 --passes 3 --jobs 2
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import val_sequences  # noqa: E402
from val_batch import cameras_below  # noqa: E402

from hybrid_vb import geometry as geo  # noqa: E402
from hybrid_vb import parallel  # noqa: E402
from hybrid_vb.hybrid import run_rollout  # noqa: E402
from hybrid_vb.metrics import error_terms, ratio_interval, summarize  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.model.rollout import rollout_sequences  # noqa: E402
from hybrid_vb.smoother import SmootherConfig  # noqa: E402


def guide_from(run, alpha: float):
    """The state hook of :class:`~hybrid_vb.online.OnlineCore`: frame t's state moved to the
    batch solution of ``run`` (its smoothed arrays; slot = column) by ``alpha``."""
    cam, pos = run.smoothed_camera, run.smoothed_positions

    def guide(t, st):
        if not np.isfinite(cam[t]).all():
            return st
        c = st.cam.clone()
        old_c = st.cam[0].double().numpy()
        step = np.r_[cam[t][:2] - old_c[:2], geo.wrap_angle(cam[t][2] - old_c[2])]
        c[0] = torch.as_tensor(old_c + alpha * step, dtype=c.dtype)
        p, v, e = st.pos.clone(), st.vel.clone(), st.prev_ego.clone()
        for n in np.flatnonzero(st.has_state[0].numpy()):
            if not np.isfinite(pos[t, n]).all():
                continue
            q = p[0, n].double().numpy()
            p[0, n] = torch.as_tensor(q + alpha * (pos[t, n] - q), dtype=p.dtype)
            if t > 0 and np.isfinite(pos[t - 1, n]).all() and bool(st.has_vel[0, n]):
                w = v[0, n].double().numpy()
                v[0, n] = torch.as_tensor(w + alpha * (pos[t, n] - pos[t - 1, n] - w),
                                          dtype=v.dtype)
        if t > 0 and np.isfinite(cam[t - 1]).all():
            ego = geo.pose_between(cam[t - 1], cam[t])
            w = e[0].double().numpy()
            e[0] = torch.as_tensor(w + alpha * (ego - w), dtype=e.dtype)
        return replace(st, cam=c, pos=p, vel=v, prev_ego=e)

    return guide


def _setup(model, smooth, seqs, cfgd):
    torch.set_num_threads(1)
    return {"model": model, "smooth": smooth, "seqs": seqs, "cfg": SmootherConfig.from_dict(cfgd)}


def _task(state, task):
    i, passes, alpha = task
    seq = state["seqs"][i]
    out, guide = [], None
    for _ in range(passes):
        run = run_rollout(state["model"], seq, state["cfg"], state["smooth"], batch=True,
                          guide=guide)
        out.append(error_terms(seq, run.smoothed_camera, run.smoothed_positions, "rollout",
                               run.smoothed_positions_cov, run.smoothed_camera_cov))
        guide = guide_from(run, alpha)
    return out


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--cameras", type=int, default=16)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--passes", type=int, default=3)
    p.add_argument("--alpha", type=float, default=1.0)
    p.add_argument("--checkpoint", default="hybrid_vb/checkpoints/vb_r_all_noisy.pt")
    a = p.parse_args()
    torch.set_num_threads(1)
    model, tcfg, calib, _ = load_checkpoint(a.checkpoint)
    seqs, cam_of, _ = val_sequences(a.cameras, a.seed)
    cfg = SmootherConfig.from_dict(calib["smoother"])
    off = [error_terms(s, r["camera"], r["positions"], "rollout", r["positions_cov"],
                       r.get("camera_cov"))
           for s, r in zip(seqs, rollout_sequences(model, seqs, tcfg.smooth_states))]
    res = [None] * len(seqs)
    tasks = [(i, a.passes, a.alpha) for i in range(len(seqs))]
    for j, out in parallel.run(_task, tasks, a.jobs, setup=_setup,
                               setup_args=(model, tcfg.smooth_states, seqs, cfg.to_dict())):
        if isinstance(out, parallel.TaskFailure):
            raise SystemExit(f"sequence {j}: {out}")
        res[j] = out
    rows = {"refine-off": off}
    for k in range(a.passes):
        rows[f"batch pass {k + 1}"] = [r[k] for r in res]
    print(f"val, {len(seqs)} sequences, {a.cameras} random cameras (seed {a.seed}), noisy, "
          f"rollout; alpha {a.alpha}")
    print("| estimate | dx | dt | in95 | dx / pass 1 | dt / pass 1 | dx / off | dt / off | "
          "cams below pass 1 dx / dt |")
    print("|---|---:|---:|---:|---|---|---|---|---|")
    p1 = rows["batch pass 1"]
    for name, t in rows.items():
        s = summarize(t)
        cells = []
        for ref in (p1, off):
            for key in ("dx", "dt"):
                r, lo, hi = ratio_interval(t, ref, key)
                cells.append(f"{r:.3f} [{lo:.3f}, {hi:.3f}]")
        below = "/".join(str(cameras_below(t, p1, k, cam_of, a.cameras)) for k in ("dx", "dt"))
        print(f"| {name} | {s['dx']:.3f} | {s['dt']:.3f} | {s.get('in95', float('nan')):.3f} | "
              + " | ".join(cells[:2]) + " | " + " | ".join(cells[2:]) + f" | {below} |")


if __name__ == "__main__":
    main()
