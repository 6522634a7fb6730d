"""The offline estimate (``smooth --estimate batch``): the whole sequence in one factor graph,
solved once, with its joint marginals.

The online run decides what the graph holds: the network reads the online refined state of
t - 1, so its predictions (and with them the learned-prior factors) are those of the online
run. :class:`BatchGraph` receives every frame the online window receives (the same
:meth:`~hybrid_vb.smoother.WindowSmoother.add_frame` call: nodes, reprojection, learned-prior,
constant-velocity, odometry and speed-prior factors) and never marginalises, freezes or
optimises until the end; :meth:`BatchGraph.solve` then runs Gauss-Newton over every frame
from the online values and reads each frame's joint marginal from one
:class:`gtsam.Marginals`. Nothing is linearised early, so the batch optimum is the maximum a
posteriori estimate of the whole graph, not the fixed-lag one.

A frame the online run could not give the graph (a network failure holds the last estimate:
no prediction, no factors) breaks the chain: the batch estimate is then not made
(:attr:`BatchGraph.failed` says why) and the result carries the online estimate instead,
flagged ``batch_failed``.
"""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np

from .smoother import SmootherConfig, WindowSmoother

#: the absolute-motion prior the batch graph holds by default (factors/speed_prior.py: walking
#: ring at 0.44 m per 0.4 s step, std 0.26; standing std 0.03, weight 0.14; on every track's
#: step), chosen on val with 16 random cameras (scripts/val_batch.py, docs/RESULTS.md)
BATCH_SPEED_PRIOR = (0.14, 0.03, 0.44, 0.26)
BATCH_SPEED_ON = "tracks"

#: Gauss-Newton iterations of the one batch solve (the online window does cfg.max_iters)
BATCH_ITERS = 30
BATCH_STEP_TOL = 1e-6  # m, rad: the batch solve converges (the online one stops at 1e-3)


class BatchSmoother(WindowSmoother):
    """A window that holds every frame: joint marginals from one :class:`gtsam.Marginals`
    of the whole graph at its current values (cached until the values change)."""

    def __init__(self, cfg: SmootherConfig, intrinsics, camera_height: float,
                 image_height: float | None = None):
        super().__init__(cfg, intrinsics, camera_height, image_height)
        self._marginals = None

    def optimize(self) -> float:
        self._marginals = None
        return super().optimize()

    def _joint_cov(self, keys: list[int]) -> np.ndarray:
        """Joint marginal covariance of ``keys`` (in order, tangent spaces as
        :meth:`WindowSmoother._joint_cov`)."""
        if self._marginals is None:
            self._marginals = gtsam.Marginals(self.graph(), self.values)
        jm = self._marginals.jointMarginalCovariance(gtsam.KeyVector(keys))
        return np.block([[np.asarray(jm.at(a, b)) for b in keys] for a in keys])


class BatchGraph:
    """Every frame of an online run in one graph (:mod:`hybrid_vb.batch`). ``cfg``: the
    online window's config (the factors and noise are the same; the window is unbounded and
    nothing is frozen); ``speed_prior``: add the absolute-motion prior
    (:data:`BATCH_SPEED_PRIOR`) where ``cfg`` has none."""

    def __init__(self, cfg: SmootherConfig, intrinsics, camera_height: float,
                 speed_prior: bool = True, image_height: float | None = None):
        if speed_prior and cfg.speed_prior is None:
            cfg = replace(cfg, speed_prior=BATCH_SPEED_PRIOR, speed_on=BATCH_SPEED_ON)
        bcfg = replace(cfg, window=1 << 30, relin_frames=None,
                       max_iters=max(cfg.max_iters, BATCH_ITERS),
                       step_tol=min(cfg.step_tol, BATCH_STEP_TOL))
        self.sm = BatchSmoother(bcfg, intrinsics, camera_height, image_height)
        self.failed: str | None = None

    def add_frame(self, t: int, *args, **kwargs) -> None:
        """Frame t as the online window gets it (the arguments of
        :meth:`WindowSmoother.add_frame`); an error marks the batch failed, never raises."""
        if self.failed is not None:
            return
        if t > 0 and (t - 1) not in self.sm.tracks:
            self.fail(f"frame {t - 1} is missing from the graph")
            return
        try:
            self.sm.add_frame(t, *args, **kwargs)
        except Exception as exc:  # the online run goes on; the batch is not made
            self.fail(f"frame {t}: {type(exc).__name__}: {exc}")

    def fail(self, why: str) -> None:
        if self.failed is None:
            self.failed = " ".join(why.split())[:200]

    def solve(self) -> list:
        """Optimise the whole graph; ``[(t, Estimate by node), ...]`` for every frame, in
        order (covariances world axes, without the drift term). Raises on failure (and marks
        the batch failed)."""
        if self.failed is not None:
            raise RuntimeError(self.failed)
        try:
            self.sm.optimize()
            return [(t, self.sm.estimate(t)) for t in self.sm.frames()]
        except Exception as exc:
            self.fail(f"solve: {type(exc).__name__}: {exc}")
            raise
