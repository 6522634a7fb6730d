"""Smoother variants on one val camera, against refine-off (validation data only; the held-out
scenes are never read). Diagnostic, not part of the package.

    python scripts/val_variants.py W H FOV CAM_HEIGHT K NAME=key:value,... [NAME=...]

K val sequences (evenly spaced; a large K = all). Each NAME runs the shipped model's calibrated
smoother with the listed SmootherConfig fields changed (``x2`` multiplies, ``a/b/c`` is a
tuple, ``None`` clears; drift off) and prints rollout dx, dt, dx_rel, dr and the worse of the
dx and dt ratios on / off. Example:
``python scripts/val_variants.py 800 600 100 1.0 1000 base= net=feedback:network``.
"""

import copy
import sys
import time

import numpy as np
import torch

from hybrid_vb.calibration import refine_off_metrics, rollout_metrics
from hybrid_vb.data.render import CameraConfig, RenderConfig
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.smooth import DEFAULT_CHECKPOINT
from hybrid_vb.smoother import SmootherConfig
from hybrid_vb.train_data import split_sequences


def parse_value(cur, v: str):
    if v == "None":
        return None
    if v.startswith("x"):
        m = float(v[1:])
        return tuple(c * m for c in cur) if isinstance(cur, tuple) else cur * m
    if isinstance(cur, str):
        return v
    if isinstance(cur, bool):
        return v == "True"
    if isinstance(cur, int):
        return int(v)
    return tuple(float(x) for x in v.split("/")) if "/" in v else float(v)


def variant(base: SmootherConfig, spec: str) -> tuple[str, SmootherConfig]:
    name, _, kv = spec.partition("=")
    cfg = copy.deepcopy(base)
    for item in filter(None, kv.split(",")):
        key, v = item.split(":")
        setattr(cfg, key, parse_value(getattr(cfg, key), v))
    return name, cfg


def val_sequences(w, h, fov, ch, k=None):
    rc = RenderConfig(camera=CameraConfig(w, h, fov, ch), condition="noisy")
    seqs = split_sequences("all", "intra", "val", "noisy", render=rc)
    return seqs[::max(1, len(seqs) // k)][:k] if k else seqs


def fmt(m: dict) -> str:
    return f"dx {m['dx']:.3f} dt {m['dt']:.3f} dx_rel {m['dx_rel']:.3f} dr {m['dr']:.4f}"


def main() -> None:
    torch.set_num_threads(1)
    np.seterr(all="ignore")
    model, _, calib, _ = load_checkpoint(DEFAULT_CHECKPOINT)
    w, h, fov, ch, k = (int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]),
                        float(sys.argv[4]), int(sys.argv[5]))
    seqs = val_sequences(w, h, fov, ch, k)
    off = refine_off_metrics(model, [("val", seqs)])[0]
    print(f"{len(seqs)} val sequences, {w}x{h} {fov:g} deg {ch:g} m")
    print(f"{'refine-off':12s} {fmt(off)}", flush=True)
    base = SmootherConfig.from_dict(calib["smoother"])
    base.drift_sigma = None
    for spec in sys.argv[6:]:
        name, cfg = variant(base, spec)
        t0 = time.time()
        m = rollout_metrics(model, seqs, cfg)
        ratio = max(m["dx"] / off["dx"], m["dt"] / off["dt"])
        print(f"{name:12s} {fmt(m)} worse ratio {ratio:.3f} ({time.time() - t0:.0f} s)",
              flush=True)


if __name__ == "__main__":
    main()
