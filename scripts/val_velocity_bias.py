"""Val-only: the online hybrid with the network's velocity factors' mean shifted by ``b`` (camera
frame, m per step) or other config overrides, paired against the first variant and the network
alone (95 % paired bootstrap). Val parts of the three training scenes, K random cameras.

    python scripts/val_velocity_bias.py 16 7 \
        '{"base":[0,0,{}],"bx035":[0.035,0,{}],"novel":[0,0,{"velocity_prior":false}]}'
"""

import json
import sys
from multiprocessing import get_context

import numpy as np
import torch

sys.path.insert(0, "scripts")
from dataclasses import replace

from absmotion_probe import val_sequences

from hybrid_vb.hybrid import run_rollout
from hybrid_vb.metrics import error_terms, ratio_interval, summarize
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.model.rollout import rollout_sequences
from hybrid_vb.smoother import SmootherConfig

torch.set_num_threads(1)
K = int(sys.argv[1])
seed = int(sys.argv[2])
variants = json.loads(sys.argv[3])  # name -> [bx, by, cfg overrides dict]
seqs, cam_of, cams = val_sequences(K, seed)
model, cfg, cal, _ = load_checkpoint("hybrid_vb/checkpoints/vb_r_all_noisy.pt")
base = SmootherConfig.from_dict(cal["smoother"])


def task(arg):
    name, i = arg
    seq = seqs[i]
    if name == "net":
        raw = rollout_sequences(model, [seq])[0]
        return (
            name,
            i,
            error_terms(
                seq,
                raw["camera"] if isinstance(raw, dict) else raw.camera,
                raw["positions"] if isinstance(raw, dict) else raw.positions,
                "rollout",
            ),
        )
    bx, by, over = variants[name]

    def hook(t, p):
        p.vel[:, 0] += bx
        p.vel[:, 1] += by

    run = run_rollout(model, seq, replace(base, **over), on_prediction=hook)
    return name, i, error_terms(seq, run.camera, run.positions, "rollout", run.positions_cov)


names = ["net"] + list(variants)
tasks = [(n, i) for n in names for i in range(len(seqs))]
res = {n: [None] * len(seqs) for n in names}
with get_context("fork").Pool(2) as pool:
    for n, i, t in pool.imap_unordered(task, tasks, chunksize=4):
        res[n][i] = t
ref = list(variants)[0]
for n in names:
    s = summarize(res[n])
    line = f"{n:24s} dx {s['dx']:.3f} dt {s['dt']:.3f}"
    if n != "net":
        for key in ("dx", "dt"):
            r = ratio_interval(res[n], res["net"], key)
            line += f" | {key}/net {r[0]:.3f} [{r[1]:.3f},{r[2]:.3f}]"
        if n != ref:
            for key in ("dx", "dt"):
                r = ratio_interval(res[n], res[ref], key)
                line += f" | {key}/{ref} {r[0]:.3f} [{r[1]:.3f},{r[2]:.3f}]"
        # per-camera count below net on dt
        pc = sum(
            1
            for c in range(K)
            if summarize([res[n][i] for i in np.flatnonzero(cam_of == c)])["dt"]
            < summarize([res["net"][i] for i in np.flatnonzero(cam_of == c)])["dt"]
        )
        line += f" | dt cams<net {pc}/{K}"
        if "in95" in s:
            line += f" in95 {s['in95']:.3f}"
    print(line, flush=True)
