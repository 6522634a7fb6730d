"""The speed prior (factors/speed_prior.py) on the three shipped examples: refine-off, today's
refine-on and refine-on with the speed prior (rollout, each example's own condition; dx / dt).

    python scripts/examples_speed_prior.py
"""

from dataclasses import replace

import torch

from hybrid_vb.hybrid import run_rollout
from hybrid_vb.metrics import error_terms, summarize
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.model.rollout import rollout_sequences
from hybrid_vb.sequence import load_sequence
from hybrid_vb.smoother import SmootherConfig

torch.set_num_threads(1)
model, tcfg, calib, _ = load_checkpoint("hybrid_vb/checkpoints/vb_i_all_noisy.pt")
base = SmootherConfig.from_dict(calib["smoother"])
PRIOR = (0.14, 0.03, 0.44, 0.19)
for f in ("examples/students_noisy.npz", "examples/eth_noisy.npz", "examples/hotel_ideal.npz"):
    seq = load_sequence(f)
    raw = rollout_sequences(model, [seq])[0]
    m = summarize([error_terms(seq, raw["camera"], raw["positions"], "rollout")])
    line = [f"{f}: off {m['dx']:.3f}/{m['dt']:.3f}"]
    variants = (("today", base),
                ("speed tracks", replace(base, speed_prior=PRIOR, speed_on="tracks")),
                ("speed both", replace(base, speed_prior=PRIOR, speed_on="both")))
    for name, cfg in variants:
        run = run_rollout(model, seq, cfg)
        m = summarize([error_terms(seq, run.camera, run.positions, "rollout")])
        line.append(f"{name} {m['dx']:.3f}/{m['dt']:.3f}")
    print(" | ".join(line))
