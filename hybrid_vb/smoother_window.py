"""The window upkeep of the window smoother (:class:`WindowMixin`, a base of
:class:`~hybrid_vb.smoother.WindowSmoother`): factors older than ``relin_frames`` frozen into
``LinearContainerFactor``s, and frames leaving the window marginalised exactly (the linearised
factors touching them eliminated, the remainder kept as a linear prior on the separator)."""

from __future__ import annotations

import gtsam

from .smoother_base import PERSISTENT, _Factor, _frame_of, pkey, vkey, xkey


class WindowMixin:
    """Freezing and marginalisation of a :class:`~hybrid_vb.smoother.WindowSmoother`: it edits
    ``factors``, ``values``, ``tracks``, ``_track_sets``, ``_seen`` and ``drift``, and drops the
    cached Bayes tree ``_bt``."""

    # ------------------------------------------------------------------ window upkeep
    def freeze(self, t: int) -> None:
        """Linearise (once, here) the nonlinear factors whose newest frame is older than
        ``t - relin_frames + 1``."""
        k = self.cfg.relin_frames
        if k is None:
            return
        for f in self.factors:
            if f.live and max(f.frames) <= t - k:
                f.factor = gtsam.LinearContainerFactor(f.factor.linearize(self.values),
                                                       self.values)
                f.live = False

    def marginalize_before(self, t_keep: int) -> None:
        """Marginalise every frame older than ``t_keep`` out of the window."""
        for f0 in [f for f in self.frames() if f < t_keep]:
            self._marginalize(f0)

    def _marginalize(self, f0: int) -> None:
        old = [xkey(f0)] + [pkey(f0, n) for n in self.tracks[f0]]
        if f0 in self.drift:
            old.append(vkey(f0))
            self.drift.discard(f0)
        touching = [f for f in self.factors if min(f.frames) == f0]
        rest = [f for f in self.factors if min(f.frames) != f0]
        gfg = gtsam.GaussianFactorGraph()
        for f in touching:
            gfg.push_back(f.factor.linearize(self.values))
        _, remaining = gfg.eliminatePartialMultifrontal(gtsam.Ordering(old))
        for j in range(remaining.size()):
            gf = remaining.at(j)
            if gf is None or len(gf.keys()) == 0:
                continue
            frames = tuple(sorted({_frame_of(k) for k in gf.keys()
                                   if chr(gtsam.Symbol(k).chr()) != "b"})) or (PERSISTENT,)
            rest.append(_Factor(gtsam.LinearContainerFactor(gf, self.values), frames, False))
        self.factors = rest
        for k in old:
            self.values.erase(k)
        del self.tracks[f0]
        del self._track_sets[f0]
        self._seen.pop(f0, None)
        self._bt = None
