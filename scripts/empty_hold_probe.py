"""Val-only probe (issue "Absolute motion"): through a stretch of frames with nobody in view
the network's forward step decays (scripts/startup_probe.py). Re-integrates the shipped
model's refine-off camera with, on those frames, the forward step (and optionally the turn) of
the last step with someone in view, and prints dt against the network's own, by camera; and
two oracles given the true turn on those frames (network's forward step, or held). Also the
forward ratio by how long the empty stretch has lasted.

    python scripts/empty_hold_probe.py 16 7    # val, 16 random cameras (seed 7), noisy, rollout

A re-integration: the network's later predictions are not re-run from the held state.
"""

import sys

import numpy as np
import torch

sys.path.insert(0, "scripts")
from absmotion_probe import integrate, val_sequences  # noqa: E402

from hybrid_vb import geometry as geo  # noqa: E402
from hybrid_vb.metrics import gt_in_first_camera, ratio_interval  # noqa: E402
from hybrid_vb.model.checkpoint import load_checkpoint  # noqa: E402
from hybrid_vb.model.rollout import rollout_sequences  # noqa: E402


class _T:  # one sequence's per-frame camera errors, as metrics' ErrorTerms for ratio_interval
    def __init__(self, dt):
        self.dt = dt


def pooled(terms) -> float:
    return float(np.concatenate([x.dt for x in terms]).mean())


def held(steps: np.ndarray, empty: np.ndarray, axes) -> np.ndarray:
    """``steps`` (T-1, 3) with, on each step into an empty frame, ``axes`` of the last step
    into a frame with someone in view (none yet: unchanged)."""
    out = steps.copy()
    last = None
    for k in range(len(steps)):
        if empty[k + 1] and last is not None:
            out[k, axes] = last[axes]
        elif not empty[k + 1]:
            last = steps[k]
    return out


def main():
    K = int(sys.argv[1]) if len(sys.argv) > 1 else 16
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 7
    ckpt = sys.argv[3] if len(sys.argv) > 3 else "hybrid_vb/checkpoints/vb_r_all_noisy.pt"
    torch.set_num_threads(1)
    seqs, cam_of, _ = val_sequences(K, seed)
    model, tcfg, _, _ = load_checkpoint(ckpt)
    raw = rollout_sequences(model, seqs, tcfg.smooth_states)
    variants = {"network": None, "hold forward": [0], "hold forward and turn": [0, 2],
                "hold the whole step": [0, 1, 2],
                "oracle: the true turn on those frames": None,
                "oracle: the true turn, forward held": [0]}
    res = {k: [] for k in variants}
    runs = []  # (true forward, network forward, held forward, frames into the empty stretch)
    for seq, r in zip(seqs, raw):
        cam_gt, _ = gt_in_first_camera(seq)
        empty = ~seq.observed.any(1)
        steps = geo.pose_between(r["camera"][:-1], r["camera"][1:])
        true = geo.pose_between(cam_gt[:-1], cam_gt[1:])
        hf = held(steps, empty, [0])
        n, seen = 0, False
        for k in range(len(steps)):  # step k leads to frame k + 1
            n = n + 1 if empty[k + 1] else 0
            if n and seen:
                runs.append((true[k, 0], steps[k, 0], hf[k, 0], n))
            seen = seen or not empty[k + 1]
        oracle = steps.copy()  # oracle: the true turn on the steps into empty frames
        oracle[empty[1:], 2] = true[empty[1:], 2]
        for name, axes in variants.items():
            if name.startswith("oracle"):
                cam = integrate(oracle if axes is None else held(oracle, empty, axes))
            else:
                cam = r["camera"] if axes is None else integrate(held(steps, empty, axes))
            res[name].append(_T(np.linalg.norm(cam[1:, :2] - cam_gt[1:, :2], axis=-1)))
    share = np.mean(np.concatenate([~s.observed.any(1)[1:] for s in seqs]))
    print(f"{len(seqs)} val sequences, {K} cameras (seed {seed}), noisy, rollout, {ckpt} alone; "
          f"{100 * share:.0f} % of the steps lead to a frame with nobody in view")
    runs = np.array(runs)
    print("\nforward step / true (summed), steps into an empty frame after someone was seen, by "
          "frames into the empty stretch:")
    print("| frames into it | steps | network | held (last step with someone in view) |")
    print("|---|---:|---:|---:|")
    for lo, hi in [(1, 1), (2, 3), (4, 7), (8, 999)]:
        m = (runs[:, 3] >= lo) & (runs[:, 3] <= hi)
        print(f"| {lo}-{hi} | {m.sum()} | {runs[m, 1].sum() / runs[m, 0].sum():.3f} | "
              f"{runs[m, 2].sum() / runs[m, 0].sum():.3f} |")
    print("\n| camera re-integrated | dt | / network (95 % paired bootstrap) | cameras below |")
    print("|---|---:|---|---:|")
    base = res["network"]
    for name, terms in res.items():
        dt = pooled(terms)
        r, lo, hi = ratio_interval(terms, base, "dt")
        below = sum(pooled([terms[i] for i in np.flatnonzero(cam_of == c)])
                    < pooled([base[i] for i in np.flatnonzero(cam_of == c)]) for c in range(K))
        print(f"| {name} | {dt:.3f} | x{r:.3f} [{lo:.3f}, {hi:.3f}] | {below}/{K} |")


if __name__ == "__main__":
    main()
