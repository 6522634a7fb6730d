"""How far the residual base of a track only in the state lies from its target, with and
without the relative position transformation (the "w/o RelTransform" ablation's confound,
docs/RESULTS.md). Reads no network: the bases are the t - 1 ground-truth state's.

    python scripts/norel_base.py [--scene eth] [--sequences 40]

Renders the scene's intra test part (noisy, default camera, seed 0), takes its first K
sequences with a track and, over every one-step frame sample, the tracks with a t - 1 state,
no box at t and a target (the position at t in the camera frame of t - 1). Prints the median
distance from that target of ``p + v`` in the camera frame of t - 1 (the transform's base) and
of the world-frame ``p + v`` that the shipped abl_norel_*.pt were trained to correct
(``ModelConfig.norel_zero_base`` False).
"""

import argparse

import numpy as np
import torch

from hybrid_vb.data import render as R
from hybrid_vb.model.dataset import FrameDataset
from hybrid_vb.model.features import relative_state


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="eth")
    p.add_argument("--sequences", type=int, default=40, metavar="K")
    a = p.parse_args()
    seqs = [s for s in R.render_scene(a.scene, "intra", "test", R.RenderConfig(condition="noisy"),
                                      seed=0) if s.N > 0][:a.sequences]
    ds = FrameDataset(seqs, 5)
    b = ds.batch(np.arange(len(ds)))
    inp = b["inputs"]
    so = inp.has_state & ~inp.obs & b["has_pos_gt"]
    p_rel, v_rel = relative_state(inp)
    hv = (inp.has_vel & inp.has_state)[..., None]
    world = inp.state_pos + torch.where(hv, inp.state_vel, torch.zeros_like(inp.state_vel))
    d_world = (world - b["pos_gt"]).norm(dim=-1)[so]
    d_rel = (p_rel + v_rel - b["pos_gt"]).norm(dim=-1)[so]
    print(f"{a.scene} intra test, noisy, {len(seqs)} sequences, {int(so.sum())} state-only "
          f"track samples: median distance of the base from the target: world-frame p + v "
          f"{float(d_world.median()):.2f} m, camera-frame p + v (relative transform) "
          f"{float(d_rel.median()):.2f} m")


if __name__ == "__main__":
    main()
