"""The sequences a training run uses (:mod:`hybrid_vb.train`): each part's rendered sequences
(scene, split, condition, random cameras), an evenly spaced subset of them, and the model's own
rollout states handed back to the frame dataset for scheduled sampling."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import torch

from .data.eth_ucy import TRAIN_SCENES
from .data.render import CameraConfig, RenderConfig, random_cameras, render_scene
from .data.splits import cross_train_scenes
from .errors import HybridVBError
from .model.config import TrainConfig
from .model.dataset import FrameDataset
from .model.rollout import rollout_sequences


def split_sequences(scene: str, split: str, part: str, condition: str, seed: int = 0,
                    render: RenderConfig | None = None,
                    cameras: list[CameraConfig] | None = None) -> list:
    """The sequences of one part: intra = the scene's own part; cross = the part of the two
    other scenes (train / val) or all of ``scene`` (test). ``cameras``: the i-th sequence of
    each scene is rendered with camera ``i % len(cameras)`` (same sequences, many cameras)."""
    if cameras:
        out = []
        for c, cam in enumerate(cameras):
            got = split_sequences(scene, split, part, condition, seed,
                                  replace(render or RenderConfig(condition=condition),
                                          camera=cam))
            out.extend(q for i, q in enumerate(got) if i % len(cameras) == c)
        return out
    cfg = render or RenderConfig(condition=condition)
    if scene == "all":  # the union of the three training scenes' parts (intra split only)
        if split != "intra":
            raise HybridVBError("--scene all needs --split intra")
        scenes = list(TRAIN_SCENES)
    elif split == "intra" or part == "test":
        scenes = [scene]
    else:
        scenes = list(cross_train_scenes(scene))
    out = []
    for s in scenes:
        out.extend(q for q in render_scene(s, split, part, cfg, seed=seed) if q.N > 0)
    return out


def part_cameras(cfg: TrainConfig, part: str) -> list[CameraConfig] | None:
    """The random cameras a part is rendered with (``cfg.cameras`` of them; train and val
    drawn apart), or None for the default camera."""
    if not cfg.cameras:
        return None
    return random_cameras(cfg.cameras, cfg.camera_seed + (part != "train"))


def part_sequences(cfg: TrainConfig, part: str) -> list:
    """The train or val sequences ``cfg`` trains on (its scene, split, condition, cameras)."""
    return split_sequences(cfg.scene, cfg.split, part, cfg.condition,
                           cameras=part_cameras(cfg, part))


def refresh_rollout_states(model, ds: FrameDataset, smooth_states: bool):
    """Run the model over the training sequences and hand its states to the dataset."""
    model.eval()
    with torch.no_grad():
        res = rollout_sequences(model, ds.sequences, smooth_states)
    model.train()
    pos, vel, st, hv, cams, ps, vs, es = [], [], [], [], [], [], [], []
    for r in res:
        ins = r["in_state"]
        prev = np.zeros_like(ins)
        prev[1:] = ins[:-1]
        pos.append(np.nan_to_num(r["positions"], nan=0.0).reshape(-1, 2))
        vel.append(np.nan_to_num(r["velocities"], nan=0.0).reshape(-1, 2))
        st.append(ins.reshape(-1))
        hv.append((ins & prev).reshape(-1))
        cams.append(r["camera"])
        ps.append(r["pos_std"].reshape(-1))
        vs.append(r["vel_std"].reshape(-1))
        es.append(r["ego_std"])
    ds.set_rollout_states(np.concatenate(pos), np.concatenate(vel), np.concatenate(st),
                          np.concatenate(hv), np.concatenate(ps), np.concatenate(vs), cams, es)


def every_kth(seqs: list, max_count: int | None) -> list:
    """At most ``max_count`` of ``seqs``, evenly spaced (every k-th); all when None."""
    if not max_count or len(seqs) <= max_count:
        return list(seqs)
    return list(seqs[::math.ceil(len(seqs) / max_count)])[:max_count]

