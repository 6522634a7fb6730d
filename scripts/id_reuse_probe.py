"""Val-only: what a tracker that hands a lost track's id to someone else costs. DeepSORT-like
trackers re-identify: a person who leaves the view may have their id given to a newcomer a
few frames later, anywhere in the image. Renders val of the three training scenes with K
random cameras (absmotion_probe's draw), then merges tracks: each track that ends is followed,
within ``--max-gap`` frames, by the first track that starts after it (another person), which
takes its id (its boxes and its truth move into the ended track's column). Runs what ``smooth
FILE`` runs (the batch, the network alone beside it) on the drawn ids and on the reused ones,
with the stream's jump gate (hybrid_vb/id_jumps.py) off and on (", gated"); prints dx / dt /
in95 pooled and paired-bootstrap ratios (docs/RESULTS.md, "A reused track id").

    python scripts/id_reuse_probe.py --cameras 16 --seed 7 --jobs 2 --save runs/reuse7.npz
    python scripts/id_reuse_probe.py --pooled runs/reuse7.npz runs/reuse8.npz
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
from val_clipped import pooled_terms, save_terms  # noqa: E402

from hybrid_vb import id_jumps, parallel  # noqa: E402
from hybrid_vb.data.eth_ucy import HELD_OUT_SCENES, TRAIN_SCENES  # noqa: E402
from hybrid_vb.metrics import error_terms, ratio_interval, summarize  # noqa: E402
from hybrid_vb.smooth import Estimator  # noqa: E402

VARIANTS = ("drawn ids", "ids reused", "drawn ids, gated", "ids reused, gated")


def near_in_image(box_a, box_b) -> bool:
    """A tracker's image gate (as DeepSORT's on its Kalman box): ``box_b``'s centre within one
    box width and half a box height of ``box_a``'s, its height within 0.7-1.4 of it."""
    ca, cb = 0.5 * (box_a[:2] + box_a[2:]), 0.5 * (box_b[:2] + box_b[2:])
    wa, ha, hb = box_a[2] - box_a[0], box_a[3] - box_a[1], box_b[3] - box_b[1]
    return bool(abs(cb[0] - ca[0]) <= wa and abs(cb[1] - ca[1]) <= 0.5 * ha
                and 0.7 <= hb / ha <= 1.4)


def reuse_ids(seq, max_gap: int, image_gate: bool = False):
    """``(seq with ids reused, number of merges)``: greedily, in the order tracks end, the
    first track starting 1 to ``max_gap`` frames after a track's last box (and not yet merged
    either way) moves into that track's column; its column is dropped. ``image_gate``: only
    a newcomer :func:`near_in_image` the lost track's last box (a tracker's own gate).
    Per-frame fields (boxes, ``gt_positions``, a ``bottom_cut`` extra) follow; the
    ``gt_heights`` extra keeps the first person's (the estimator does not read it)."""
    obs = seq.observed
    if seq.N < 2:
        return seq, 0
    seen = obs.any(0)
    first = np.where(seen, obs.argmax(0), seq.T)
    last = np.where(seen, seq.T - 1 - obs[::-1].argmax(0), -1)
    boxes = seq.boxes.copy()
    gt = None if seq.gt_positions is None else seq.gt_positions.copy()
    cut = seq.extras.get("bottom_cut")
    cut = None if cut is None else np.array(cut)
    used, drop = set(), []
    for a in np.argsort(last, kind="stable"):
        if not seen[a] or a in used or last[a] >= seq.T - 1:
            continue
        cand = [b for b in np.argsort(first, kind="stable")
                if b != a and b not in used and last[a] < first[b] <= last[a] + max_gap
                and (not image_gate or near_in_image(seq.boxes[last[a], a],
                                                     seq.boxes[first[b], b]))]
        if not cand:
            continue
        b = cand[0]
        rows = slice(first[b], None)
        boxes[rows, a] = boxes[rows, b]
        if gt is not None:
            gt[rows, a] = gt[rows, b]
        if cut is not None:
            cut[rows, a] = cut[rows, b]
        used.update((int(a), int(b)))
        drop.append(int(b))
    keep = np.setdiff1d(np.arange(seq.N), drop)
    extras = dict(seq.extras)
    if cut is not None:
        extras["bottom_cut"] = cut[:, keep]
    if "gt_heights" in extras:
        extras["gt_heights"] = np.asarray(extras["gt_heights"])[keep]
    return replace(seq, boxes=boxes[:, keep], track_ids=seq.track_ids[keep],
                   gt_positions=None if gt is None else gt[:, keep], extras=extras), len(drop)


def _setup(seqs, max_gap, threshold, image_gate=False):
    torch.set_num_threads(1)
    return {"seqs": seqs, "est": Estimator(), "max_gap": max_gap, "threshold": threshold,
            "image_gate": image_gate}


def _task(state, task):
    name, i = task
    truth = state["seqs"][i]
    if name.startswith("ids reused"):
        truth, _ = reuse_ids(truth, state["max_gap"], state["image_gate"])
    state["est"].jump_gate = name.endswith(", gated")  # the stream's (hybrid_vb/id_jumps.py)
    id_jumps.THRESHOLD = state["threshold"]
    res, _, _ = state["est"].run(truth.without_ground_truth(), "rollout", True, estimate="batch")
    ex = res.extras
    return name, i, {
        "hybrid": error_terms(truth, res.camera, res.positions, "rollout", res.positions_cov,
                              res.camera_cov),
        "network alone": error_terms(truth, res.raw_camera, res.raw_positions, "rollout",
                                     ex.get("raw_positions_cov"), ex.get("raw_camera_cov"))}


def tables(res: dict) -> None:
    print("| ids: estimate | dx | dt | in95 | camera in95 |")
    print("|---|---:|---:|---:|---:|")
    for name in VARIANTS:
        for kind in ("network alone", "hybrid"):
            if f"{name}: {kind}" not in res:
                continue
            m = summarize(res[f"{name}: {kind}"])
            print(f"| {name}: {kind} | {m['dx']:.3f} | {m['dt']:.3f} | {m['in95']:.3f} | "
                  f"{m.get('camera_in95', float('nan')):.3f} |")
    print("\n| ratio (paired bootstrap over files) | dx | dt |\n|---|---|---|")
    pairs = [("ids reused", "drawn ids"), ("ids reused, gated", "ids reused"),
             ("ids reused, gated", "drawn ids"), ("drawn ids, gated", "drawn ids")]
    for kind, (n, d) in ((k, p) for k in ("network alone", "hybrid") for p in pairs):
        num, den = f"{n}: {kind}", f"{d}: {kind}"
        if num in res and den in res:
            cells = []
            for key in ("dx", "dt"):
                r, lo, hi = ratio_interval(res[num], res[den], key)
                cells.append(f"x{r:.3f} [{lo:.3f}, {hi:.3f}]")
            print(f"| {kind}: {n} / {d} | " + " | ".join(cells) + " |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cameras", type=int, default=16)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--max-gap", type=int, default=5, help="frames between a track's last box "
                    "and its id's next owner's first (default 5: 2 s at 2.5 Hz)")
    ap.add_argument("--threshold", type=float, default=None, help="the gate's threshold "
                    "(default: hybrid_vb.id_jumps.THRESHOLD)")
    ap.add_argument("--part", choices=("val", "test"), default="val",
                    help="test: the held-out scenes' test parts (a held-out check, once)")
    ap.add_argument("--scenes", nargs="+", default=None, help="default: the training scenes "
                    "for val, the held-out ones for test")
    ap.add_argument("--every", type=int, default=1, help="every K-th file only")
    ap.add_argument("--condition", choices=("noisy", "tracked"), default="noisy",
                    help="tracked: the noisy boxes with false positives, re-linked by SORT "
                    "(its own ID switches; RESULTS 'Tracker output')")
    ap.add_argument("--image-gate", action="store_true", help="reuse an id only for a "
                    "newcomer near the lost track's last box in the image (near_in_image)")
    ap.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    ap.add_argument("--limit", type=int, default=0, help="the first N files only (a smoke run)")
    ap.add_argument("--save", type=Path, help="also write every file's error terms here")
    ap.add_argument("--pooled", type=Path, nargs="+", help="only print the tables of these "
                    "--save files together")
    a = ap.parse_args()
    if a.pooled:
        tables(pooled_terms(a.pooled))
        return
    scenes = a.scenes or (list(TRAIN_SCENES) if a.part == "val" else list(HELD_OUT_SCENES))
    seqs, _, _ = val_sequences(a.cameras, a.seed, part=a.part, scenes=scenes,
                               condition=a.condition)
    seqs = seqs[::a.every]
    if a.limit:
        seqs = seqs[:a.limit]
    merges = [reuse_ids(s, a.max_gap, a.image_gate)[1] for s in seqs]
    ids = sum(s.N for s in seqs)
    print(f"{len(seqs)} {a.part} files ({', '.join(scenes)}; {a.condition}, {a.cameras} random "
          f"cameras, seed {a.seed}); "
          f"{sum(merges)} "
          f"of {ids} track ids reused (max gap {a.max_gap} frames), in "
          f"{sum(m > 0 for m in merges)} files")
    if a.threshold is None:
        from hybrid_vb.id_jumps import THRESHOLD

        a.threshold = THRESHOLD
    tasks = [(name, i) for name in a.variants for i in range(len(seqs))]
    res = {}
    for j, out in parallel.run(_task, tasks, a.jobs, setup=_setup,
                               setup_args=(seqs, a.max_gap, a.threshold, a.image_gate)):
        if isinstance(out, parallel.TaskFailure):
            raise SystemExit(f"task {tasks[j]}: {out.message}")
        name, i, rows = out
        for kind, t in rows.items():
            res.setdefault(f"{name}: {kind}", [None] * len(seqs))[i] = t
    if a.save:
        save_terms(res, a.save)
    tables(res)


if __name__ == "__main__":
    main()
