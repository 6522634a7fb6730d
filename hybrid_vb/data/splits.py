"""The paper's splits, by time within a scene (DESIGN.md).

- ``intra``: per scene, the first 70 % of the time steps are ``train``, the next 10 % ``val``,
  the last 20 % ``test``. A sequence lies wholly in one part: the renderer cuts each observer's
  track at the boundaries.
- ``cross``: one of hotel / eth / students is the test scene (all of it is ``test``); the other
  two give ``train`` (first 90 % of their steps) and ``val`` (last 10 %). So for a scene, the
  cross ``test`` part (used when it is the test scene) overlaps its cross ``train`` / ``val``
  parts (used when another scene is tested): they never meet in one experiment.
- Held-out scenes (zara1-3, students001, uni_examples) have only a ``test`` part, the whole
  scene, under either split: they never enter a train or val part.
"""

from __future__ import annotations

from ..errors import ConfigError
from .eth_ucy import SCENES, TRAIN_SCENES, scene_spec

SPLITS = ("intra", "cross")
PARTS = ("train", "val", "test")
INTRA_FRACTIONS = (0.7, 0.1, 0.2)
CROSS_TRAIN_FRACTION = 0.9


def part_interval(scene: str, split: str, part: str, n_steps: int) -> tuple[int, int]:
    """Half-open step range ``[start, stop)`` of ``part`` of ``scene`` under ``split``.

    Raises :class:`ConfigError` for an unknown split / part or a train / val request on a
    held-out scene.
    """
    spec = scene_spec(scene)
    if split not in SPLITS:
        raise ConfigError(f"unknown split '{split}' (choose from {', '.join(SPLITS)})")
    if part not in PARTS:
        raise ConfigError(f"unknown part '{part}' (choose from {', '.join(PARTS)})")
    if spec.held_out:
        if part != "test":
            raise ConfigError(f"scene '{scene}' is held out: it has only a 'test' part "
                              "(it never enters a train or val part)")
        return 0, n_steps
    if split == "intra":
        b1 = int(n_steps * INTRA_FRACTIONS[0])
        b2 = int(n_steps * (INTRA_FRACTIONS[0] + INTRA_FRACTIONS[1]))
        return {"train": (0, b1), "val": (b1, b2), "test": (b2, n_steps)}[part]
    b = int(n_steps * CROSS_TRAIN_FRACTION)
    return {"train": (0, b), "val": (b, n_steps), "test": (0, n_steps)}[part]


def available_parts(scene: str) -> tuple[str, ...]:
    return ("test",) if scene_spec(scene).held_out else PARTS


def cross_train_scenes(test_scene: str) -> tuple[str, ...]:
    """The two scenes that train and validate the cross-scene model tested on ``test_scene``."""
    if test_scene not in TRAIN_SCENES:
        raise ConfigError(f"cross-scene test scene must be one of {', '.join(TRAIN_SCENES)}, "
                          f"got '{test_scene}'")
    return tuple(s for s in TRAIN_SCENES if s != test_scene)


__all__ = ["SPLITS", "PARTS", "part_interval", "available_parts", "cross_train_scenes",
           "SCENES"]
