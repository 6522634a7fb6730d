"""Test-time ensembles: several independently trained networks whose predictions of each frame
are averaged (:class:`Ensemble`).

Each member is a network of the same config (trained from the same start with another seed,
say), wrapped in :class:`~hybrid_vb.model.mirror.MirrorAveraged` where the config says so. Their
rollout errors are persistent (they live in the state each carries, RESULTS "where the
rollout's error comes from") but only partly shared, so the average is a better guess than any
one; covariances are averaged (``mean C_k``, as for the mirror), so the smoother's calibration
fits the averaged predictions as it fits one member's. A checkpoint stores the first member's
weights under ``state_dict`` and the others' under ``members`` (``load_checkpoint`` rebuilds it).
"""

from __future__ import annotations

import torch

from .features import FrameInputs
from .mirror import average_outputs


class Ensemble(torch.nn.Module):
    """``members`` (networks of one config, each plain or mirror-averaged) whose every
    prediction is their average (:func:`~hybrid_vb.model.mirror.average_outputs`). Same inputs
    and outputs as one member; inference only."""

    def __init__(self, members: list[torch.nn.Module]):
        super().__init__()
        if not members:
            raise ValueError("an ensemble needs at least one member")
        self.members = torch.nn.ModuleList(members)
        self.cfg = members[0].cfg
        self.predicts_camera = getattr(members[0], "predicts_camera", True)

    def forward(self, inp: FrameInputs) -> dict:
        return average_outputs([m(inp) for m in self.members])


def bare(model: torch.nn.Module) -> list[torch.nn.Module]:
    """The plain networks inside ``model`` (an ensemble, a mirror-averaged network or a
    network), in member order."""
    from .mirror import MirrorAveraged

    nets = list(model.members) if isinstance(model, Ensemble) else [model]
    return [n.net if isinstance(n, MirrorAveraged) else n for n in nets]
