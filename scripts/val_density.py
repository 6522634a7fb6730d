"""Refine-on / refine-off ratios of val dx and dt, split by how many people a sequence has in
view per frame (validation data only). Diagnostic, not part of the package.

    python scripts/val_density.py W H FOV CAM_HEIGHT NAME=key:value,... [NAME=...]

Variants as in ``scripts/val_variants.py`` (``chosen=`` is the shipped calibration, drift off).
"""

import sys

import numpy as np
import torch

from hybrid_vb.hybrid import run_rollout
from hybrid_vb.metrics import error_terms, summarize
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.model.rollout import rollout_sequences
from hybrid_vb.smooth import DEFAULT_CHECKPOINT
from hybrid_vb.smoother import SmootherConfig

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from val_variants import val_sequences, variant  # noqa: E402


def main() -> None:
    torch.set_num_threads(1)
    np.seterr(all="ignore")
    model, _, calib, _ = load_checkpoint(DEFAULT_CHECKPOINT)
    w, h, fov, ch = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
    seqs = val_sequences(w, h, fov, ch)
    dens = np.array([s.observed.sum(1).mean() for s in seqs])
    classes = {"< 4 in view": dens < 4, "4-8": (dens >= 4) & (dens < 8), ">= 8": dens >= 8}
    off = [error_terms(s, r["camera"], r["positions"], "rollout")
           for s, r in zip(seqs, rollout_sequences(model, seqs))]
    print(f"{w}x{h} {fov:g} deg {ch:g} m, sequences:",
          {k: int(v.sum()) for k, v in classes.items()}, flush=True)
    base = SmootherConfig.from_dict(calib["smoother"])
    base.drift_sigma = None
    for spec in sys.argv[5:]:
        name, cfg = variant(base, spec)
        on = []
        for s in seqs:
            r = run_rollout(model, s, cfg)
            on.append(error_terms(s, r.camera, r.positions, "rollout"))
        parts = []
        for cname, m in classes.items():
            idx = np.flatnonzero(m)
            if idx.size == 0:
                continue
            a, b = summarize([on[i] for i in idx]), summarize([off[i] for i in idx])
            parts.append(f"{cname}: dx x{a['dx'] / b['dx']:.3f} dt x{a['dt'] / b['dt']:.3f}")
        print(f"{name:10s}", " | ".join(parts), flush=True)


if __name__ == "__main__":
    main()
