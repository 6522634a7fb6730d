"""Val-only: the estimate on boxes as a detector gives them, clipped to the image. The renderer
draws a near person's whole box even where it reaches past the image's border (12 % of val
boxes reach past the bottom on 16 random cameras); a real detector or tracker cuts it at the
border. Renders val of the three training scenes with K random cameras (absmotion_probe's
draw) and runs what ``smooth FILE`` runs (the batch, and the network alone beside it) on the
rendered boxes and on the same boxes clipped to ``[0, W] x [0, H]``, with a cut box made whole
(``SmootherConfig.extend_cut``, hybrid_vb/cut_boxes.py) and as it is; prints dx / dt / in95
pooled and paired-bootstrap ratios (docs/RESULTS.md, "A box the bottom border cut, made
whole").

    python scripts/val_clipped.py --cameras 16 --seed 7 --jobs 2 --save runs/clipped7.npz
    python scripts/val_clipped.py --cameras 16 --seed 8 --jobs 2 --save runs/clipped8.npz
    python scripts/val_clipped.py --pooled runs/clipped7.npz runs/clipped8.npz

"clipped, all borders whole" also mends boxes cut at a side or the top
(``cut_boxes.MEND_SIDES``, a probe; not adopted).

``--protocol one-step``: the paper's protocol instead (frame t from the true state of t - 1;
the hybrid is its per-frame graph), which reads a sequence as a whole
(``cut_boxes.whole_sequence``).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from absmotion_probe import val_sequences  # noqa: E402

from hybrid_vb import cut_boxes, parallel  # noqa: E402
from hybrid_vb.data.render import clip_to_image  # noqa: E402
from hybrid_vb.metrics import ErrorTerms, error_terms, ratio_interval, summarize  # noqa: E402
from hybrid_vb.smooth import Estimator  # noqa: E402

#: name -> (boxes, extend_cut, cut_boxes.MEND_SIDES)
VARIANTS = {"rendered": ("rendered", True, False), "rendered, as is": ("rendered", False, False),
            "clipped, as is": ("clipped", False, False),
            "clipped, made whole": ("clipped", True, False),
            "clipped, all borders whole": ("clipped", True, True)}
#: rows -> the row each is divided by
RATIOS = [("rendered", "rendered, as is"), ("clipped, as is", "rendered"),
          ("clipped, made whole", "rendered"), ("clipped, made whole", "clipped, as is"),
          ("clipped, all borders whole", "clipped, made whole")]


def clip_boxes(seq):
    """``seq`` with every box clipped to the image, as a detector reports it (what ``data
    build --clip-boxes`` renders)."""
    W, H = (float(v) for v in seq.image_size)
    return replace(seq, boxes=clip_to_image(seq.boxes, W, H))


def _setup(seqs, protocol="rollout"):
    torch.set_num_threads(1)
    return {"seqs": seqs, "est": Estimator(), "protocol": protocol}


def _task(state, task):
    name, i = task
    boxes, extend, sides = VARIANTS[name]
    cut_boxes.MEND_SIDES = sides
    truth = state["seqs"][i]
    seq = clip_boxes(truth) if boxes == "clipped" else truth
    est, protocol = state["est"], state["protocol"]
    if protocol == "one-step":  # it reads the true state of t - 1
        est.one_step_cfg = replace(est.one_step_cfg, extend_cut=extend)
        res, _, _ = est.run(seq, "one-step", True)
    else:
        est.smoother_cfg = replace(est.smoother_cfg, extend_cut=extend)
        res, _, _ = est.run(seq.without_ground_truth(), "rollout", True, estimate="batch")
    ex = res.extras
    return name, i, {
        "hybrid": error_terms(truth, res.camera, res.positions, protocol, res.positions_cov,
                              res.camera_cov),
        "network alone": error_terms(truth, res.raw_camera, res.raw_positions, protocol,
                                     ex.get("raw_positions_cov"), ex.get("raw_camera_cov"))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cameras", type=int, default=16)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--limit", type=int, default=0, help="the first N files only (a smoke run)")
    ap.add_argument("--files", type=Path, nargs="+", help="sequence files (or folders of them) "
                    "with ground truth to run instead of rendered val (a held-out check)")
    ap.add_argument("--protocol", choices=("rollout", "one-step"), default="rollout")
    ap.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    ap.add_argument("--save", type=Path, help="also write every file's error terms here "
                    "(.npz), for --pooled")
    ap.add_argument("--pooled", type=Path, nargs="+", help="only print the tables of these "
                    "--save files together (their files pooled)")
    a = ap.parse_args()
    if a.pooled:
        tables(pooled_terms(a.pooled))
        return
    if a.files:
        from hybrid_vb.sequence import load_sequence
        from hybrid_vb.smooth_jobs import expand_inputs

        seqs = [load_sequence(p) for p in expand_inputs(a.files)]
        what = f"{len(seqs)} files of {', '.join(str(p) for p in a.files)}"
    else:
        seqs, _, _ = val_sequences(a.cameras, a.seed)
        what = f"{len(seqs)} val files ({a.cameras} random cameras, seed {a.seed})"
    if a.limit:
        seqs = seqs[:a.limit]
    past = sum(int((s.boxes[s.observed][:, 3] > s.image_size[1] + 1).sum()) for s in seqs)
    total = sum(int(s.observed.sum()) for s in seqs)
    print(f"{what}; {a.protocol}; {total} boxes, {past} reaching past the bottom border")
    tasks = [(name, i) for name in a.variants for i in range(len(seqs))]
    res: dict[str, list] = {}
    done = 0
    for j, out in parallel.run(_task, tasks, a.jobs, setup=_setup,
                                 setup_args=(seqs, a.protocol)):
        if isinstance(out, parallel.TaskFailure):
            raise SystemExit(f"task {tasks[j]}: {out.message}")
        name, i, rows = out
        for kind, t in rows.items():
            res.setdefault(f"{name}: {kind}", [None] * len(seqs))[i] = t
        done += 1
        if done % 50 == 0 or done == len(tasks):
            print(f"{done}/{len(tasks)} runs", file=sys.stderr, flush=True)
    if a.save:
        save_terms(res, a.save)
    tables(res)


def save_terms(res: dict, path: Path) -> None:
    """Every row's terms, file by file, as one .npz (``ROW|i|FIELD`` keys)."""
    arrays = {}
    for row, terms in res.items():
        for i, t in enumerate(terms):
            for f in fields(t):
                arrays[f"{row}|{i}|{f.name}"] = np.asarray(getattr(t, f.name))
    np.savez(path, **arrays)


def pooled_terms(paths) -> dict:
    """The rows of several :func:`save_terms` files, their files one after another (a row
    in only some of them holds those files alone); prints what was pooled."""
    res: dict[str, list] = {}
    for p in paths:
        for k, v in load_terms(p).items():
            res.setdefault(k, []).extend(v)
    print(f"pooled: {', '.join(str(p) for p in paths)}, "
          f"{max(len(v) for v in res.values())} files")
    return res


def load_terms(path: Path) -> dict:
    got: dict = {}
    with np.load(path, allow_pickle=False) as z:
        for key in z.files:
            row, i, name = key.split("|")
            v = z[key]
            got.setdefault(row, {}).setdefault(int(i), {})[name] = v.item() if v.ndim == 0 else v
    return {row: [ErrorTerms(**per[i]) for i in sorted(per)] for row, per in got.items()}


def tables(res: dict) -> None:
    print("| boxes, cut box: estimate | dx | dt | in95 | camera in95 |")
    print("|---|---:|---:|---:|---:|")
    names = [n for n in VARIANTS if f"{n}: hybrid" in res]
    for name in names:
        for kind in ("network alone", "hybrid"):
            m = summarize(res[f"{name}: {kind}"])
            print(f"| {name}: {kind} | {m['dx']:.3f} | {m['dt']:.3f} | {m['in95']:.3f} | "
                  f"{m.get('camera_in95', float('nan')):.3f} |")
    print("\n| ratio (paired bootstrap over files) | dx | dt |\n|---|---|---|")
    for kind in ("network alone", "hybrid"):
        for num, den in RATIOS:
            if num not in names or den not in names:
                continue
            cells = []
            for key in ("dx", "dt"):
                r, lo, hi = ratio_interval(res[f"{num}: {kind}"], res[f"{den}: {kind}"], key)
                cells.append(f"x{r:.3f} [{lo:.3f}, {hi:.3f}]")
            print(f"| {kind}: {num} / {den} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
