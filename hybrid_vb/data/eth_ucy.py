"""The real pedestrian trajectories (ETH, Hotel, UCY) shipped in ``eth_ucy/``.

Provenance of every file: ``eth_ucy/PROVENANCE.md``. ETH comes from ``eth_orig.txt`` (the
original annotation at its true 0.4 s step, 6 frame ids); the common 4-column ``eth.txt`` has a
wrong 0.667 s step and is not used.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from ..errors import ConfigError

DATA_DIR = Path(__file__).resolve().parent / "eth_ucy"


@dataclass(frozen=True)
class SceneSpec:
    file: str
    held_out: bool  # never used for training or tuning (DESIGN.md)
    crowd: str


SCENES: dict[str, SceneSpec] = {
    "hotel": SceneSpec("hotel.txt", False, "sparse"),
    "eth": SceneSpec("eth_orig.txt", False, "mid"),
    "students": SceneSpec("students003.txt", False, "dense"),
    "zara1": SceneSpec("zara1.txt", True, "sparse"),
    "zara2": SceneSpec("zara2.txt", True, "sparse"),
    "zara3": SceneSpec("zara3.txt", True, "sparse"),
    "students001": SceneSpec("students001.txt", True, "dense"),
    "uni_examples": SceneSpec("uni_examples.txt", True, "sparse"),
}
TRAIN_SCENES = ("hotel", "eth", "students")
HELD_OUT_SCENES = tuple(s for s, spec in SCENES.items() if spec.held_out)
DT = 0.4  # seconds per annotated step in every shipped file (ETH: eth_orig.txt)


@dataclass(frozen=True)
class Trajectories:
    """All tracks of one scene on a regular time grid.

    Attributes
    ----------
    scene : str
    frame_ids : ndarray (F,) int
        Source frame number of each grid step (the scene is empty where the file has gaps).
    ped_ids : ndarray (P,) int
    positions : ndarray (F, P, 2)
        World xy in metres; NaN where the pedestrian is absent.
    dt : float
        Seconds per grid step.
    """

    scene: str
    frame_ids: np.ndarray
    ped_ids: np.ndarray
    positions: np.ndarray
    dt: float


def scene_spec(scene: str) -> SceneSpec:
    if scene not in SCENES:
        raise ConfigError(f"unknown scene '{scene}' (choose from {', '.join(SCENES)})")
    return SCENES[scene]


@cache
def load_scene(scene: str) -> Trajectories:
    """Load a scene's file onto a regular grid of steps (cached; arrays are read-only)."""
    spec = scene_spec(scene)
    raw = np.loadtxt(DATA_DIR / spec.file, dtype=np.float64)
    fid = np.rint(raw[:, 0]).astype(np.int64)
    pid = np.rint(raw[:, 1]).astype(np.int64)
    frames = np.unique(fid)
    steps = np.diff(frames)
    step = int(np.bincount(steps).argmax())
    # A step index that advances by round(gap / step) across the empty periods: no track spans
    # a gap (tracks are contiguous at the file's step), and ETH changes phase across its gaps.
    index = np.concatenate([[0], np.cumsum(np.maximum(1, np.rint(steps / step)).astype(np.int64))])
    F = int(index[-1]) + 1
    grid_fids = np.full(F, -1, dtype=np.int64)
    grid_fids[index] = frames
    # fill the (empty) grid steps inside gaps with interpolated frame ids for provenance
    known = grid_fids >= 0
    grid_fids = np.rint(np.interp(np.arange(F), np.flatnonzero(known), grid_fids[known])).astype(
        np.int64)
    peds = np.unique(pid)
    pos = np.full((F, peds.size, 2), np.nan)
    t_idx = index[np.searchsorted(frames, fid)]
    p_idx = np.searchsorted(peds, pid)
    pos[t_idx, p_idx] = raw[:, 2:4]
    for a in (grid_fids, peds, pos):
        a.setflags(write=False)
    return Trajectories(scene, grid_fids, peds, pos, DT)
