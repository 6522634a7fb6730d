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

The reads' covariances are the graph's marginals, except for two corrections measured on val
(docs/RESULTS.md, session 9): a track without a box at the frame is widened with the frames to
its nearest box (:func:`widen_unseen`, ``SmootherConfig.batch_unseen_sigma``), and with
``batch_drift="graph"`` (an option, not the default: its marginals are far too sure) they come
from a copy of the graph that holds the common drift as a variable (:func:`drift_graph`), or
with ``batch_drift="walk"`` (an option, measured on val: as honest as the ramp) a drift
velocity walking from step to step (:func:`walk_graph`).

A frame the online run could not give the graph (a network failure holds the last estimate:
no prediction, no factors) breaks the chain: the batch estimate is then not made
(:attr:`BatchGraph.failed` says why) and the result carries the online estimate instead,
flagged ``batch_failed``.
"""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np

from .robust_cv import cv_residual_scale, reweight_cv
from .smoother import SmootherConfig, SmootherFailure, WindowSmoother
from .smoother_config import BATCH_SOLVES
from .smoother_solve import _max_abs, _short
from .stationary import hold_still, stationary_steps

#: the absolute-motion prior the batch graph holds by default (factors/speed_prior.py: walking
#: ring at 0.44 m per 0.4 s step, std 0.26; standing std 0.03, weight 0.14; on every track's
#: step), chosen on val with 16 random cameras (scripts/val_batch.py, docs/RESULTS.md)
BATCH_SPEED_PRIOR = (0.14, 0.03, 0.44, 0.26)
BATCH_SPEED_ON = "tracks"

#: a last Gauss-Newton step above this (m or rad) at the iteration cap: the batch did not
#: settle (a physical bound, not tuned; on val 95 and 102 of 136 solves reach the cap, their
#: last steps a median 0.11, 3 and 5 above this bound: scripts/val_unsettled.py, seeds 7, 8)
UNSETTLED_STEP = 1.0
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
        """The batch's one solve (``cfg.batch_solve``): plain Gauss-Newton
        (:meth:`WindowSmoother.optimize`) or :meth:`optimize_checked`; returns the final graph
        error."""
        self._marginals = None
        if self.cfg.batch_solve not in BATCH_SOLVES:
            raise ValueError(f"SmootherConfig.batch_solve must be one of {BATCH_SOLVES}, "
                             f"got {self.cfg.batch_solve!r}")
        if self.cfg.batch_solve != "gn":
            return self.optimize_checked(self.cfg.batch_solve)
        return super().optimize()

    def optimize_checked(self, mode: str = "guarded") -> float:
        """Gauss-Newton with the graph error evaluated after every step; the steps, their
        ordering and the stopping rule (the largest step entry below ``step_tol``, or
        ``max_iters`` steps) are plain Gauss-Newton's. ``mode``: ``"best"`` goes on through any
        rise of the error and keeps the iterate of lowest error; ``"stop"`` ends at the first
        step that raises it (or makes it non-finite) and keeps the best values so far;
        ``"guarded"`` there finishes with damped Levenberg-Marquardt steps from the best values
        (:meth:`_damped`). Never ends above the starting error. A linear system that turns
        indeterminate after the first step (iterates run off, e.g. on a long walk without
        boxes) ends the iterations as a non-finite error does, from the best values so far;
        one indeterminate at the start raises :class:`~hybrid_vb.smoother.SmootherFailure`, as
        :meth:`WindowSmoother.optimize` does."""
        g = self.graph()
        v = self.values
        self._bt = None
        try:
            best_v, best_err = v, g.error(v)
            gfg = g.linearize(v)
            ordering = gtsam.Ordering.ColamdConstrainedLastGaussianFactorGraph(
                gfg, self.newest_keys())  # plain Gauss-Newton's ordering
            for it in range(self.cfg.max_iters):
                try:
                    delta = self._gn_step(gfg, ordering)
                except RuntimeError:  # gtsam's IndeterminantLinearSystem
                    if it == 0:
                        raise
                    if mode == "guarded":
                        best_v, best_err = self._damped(g, best_v, best_err)
                    break
                v = v.retract(delta)
                err = g.error(v)
                self.iterations = it + 1
                self.last_step = _max_abs(delta)
                finite = bool(np.isfinite(err))
                if finite and err <= best_err:
                    best_v, best_err = v, err
                elif mode != "best" or not finite:  # a rise
                    if mode == "guarded":
                        best_v, best_err = self._damped(g, best_v, best_err)
                    break
                if self.last_step < self.cfg.step_tol or it + 1 == self.cfg.max_iters:
                    break
                gfg = g.linearize(v)
        except (RuntimeError, IndexError, ValueError) as exc:
            raise SmootherFailure(_short(exc)) from None
        if not np.isfinite(best_err):
            raise SmootherFailure("non-finite graph error")
        self.values = best_v
        return best_err

    @staticmethod
    def _gn_step(gfg, ordering) -> gtsam.VectorValues:
        """One Gauss-Newton step of the linearised graph ``gfg`` (multifrontal, ``ordering``)."""
        return gfg.eliminateMultifrontal(ordering).optimize()

    def set_values(self, values: gtsam.Values) -> None:
        """Take every value of ``values`` that this graph holds too (the batch solution into
        the covariance graph; its own drift variable stays at zero)."""
        self._marginals = None
        self._bt = None
        self.values.update(values)

    def _joint_cov(self, keys: list[int]) -> np.ndarray:
        """Joint marginal covariance of ``keys`` (in order, tangent spaces as
        :meth:`WindowSmoother._joint_cov`): ``gtsam.Marginals`` at the current values, always
        (:attr:`cov_read` "final")."""
        self.cov_read = "final"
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
        reads = {k: v for k, v in (("rel_seen_scale", cfg.batch_rel_seen_scale),
                                   ("rel_range_px", cfg.batch_rel_range_px)) if v is not None}
        bcfg = replace(cfg, window=1 << 30, relin_frames=None,
                       max_iters=max(cfg.max_iters, BATCH_ITERS),
                       step_tol=min(cfg.step_tol, BATCH_STEP_TOL), rel_unseen_scale=1.0,
                       **reads)  # its tracks out of view: widen_unseen
        self.sm = BatchSmoother(bcfg, intrinsics, camera_height, image_height)
        self.failed: str | None = None
        # the covariance graph (cfg.batch_drift == "graph"): the same factors with the common
        # drift held as one variable; its marginals, at the batch solution, are the reads'
        self.cov = drift_graph(bcfg, intrinsics, camera_height, image_height)
        #: whether the last solve's covariances hold the drift (no ramp is to be added)
        self.drift_in_graph = False
        #: the steps the last solve's stationary pass held still (cfg.batch_stationary)
        self.stationary_steps = 0
        self._held = False
        #: the constant-velocity factors the last Huber pass widened (cfg.batch_accel_huber)
        self.huber_wide = 0
        #: the base std of the last Huber pass (cfg.batch_accel_huber, or from the residuals)
        self.huber_sigma = None
        self._reweighted = False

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
            return
        if self.cov is not None and kwargs.get("odometry") is not None \
                and np.isfinite(kwargs["odometry"][0]).all():
            self.cov = None  # full odometry readings: the ramp is the odometry's (config)
        if self.cov is not None:
            try:
                self.cov.add_frame(t, *args, **kwargs)
            except Exception:  # the covariances fall back to the ramp
                self.cov = None

    @property
    def unsettled(self) -> float | None:
        """The last step's largest entry (m or rad) when the last solve was plain Gauss-Newton
        (``batch_solve="gn"``) that ran to its iteration cap with a step above
        :data:`UNSETTLED_STEP` (oscillating, its result possibly far above its best iterate:
        docs/RESULTS.md, "The batch's Gauss-Newton on a long standing walk"); else None."""
        sm = self.sm
        if (sm.cfg.batch_solve == "gn" and sm.iterations >= sm.cfg.max_iters
                and sm.last_step > UNSETTLED_STEP):
            return float(sm.last_step)
        return None

    def fail(self, why: str) -> None:
        if self.failed is None:
            self.failed = " ".join(why.split())[:200]

    def solve(self) -> list:
        """Optimise the whole graph; ``[(t, Estimate by node), ...]`` for every frame, in
        order (covariances world axes, without the drift term). Raises on failure (and marks
        the batch failed)."""
        if self.failed is not None:
            raise RuntimeError(self.failed)
        self.drift_in_graph = False
        try:
            self.sm.optimize()
            st = self.sm.cfg.batch_stationary
            if st is not None and not self._held:  # standing people held still, solved again
                self._held = True
                steps = stationary_steps(self.sm, int(st[0]), float(st[1]))
                self.stationary_steps = len(steps)
                if steps:
                    hold_still(self.sm, steps, float(st[2]))
                    if self.cov is not None:
                        hold_still(self.cov, steps, float(st[2]))
                    self.sm.optimize()
            hub = self.sm.cfg.batch_accel_huber
            if hub is not None and not self._reweighted:  # Huber's kernel on the CV factors
                self._reweighted = True
                floor = self.sm.cfg.batch_accel_huber_floor
                for _ in range(int(hub[2])):
                    sigma = hub[0]
                    if floor is not None:  # the base std from this sequence's own residuals
                        s_hat = cv_residual_scale(self.sm, self.sm.values)
                        if np.isfinite(s_hat):
                            sigma = min(hub[0], max(floor, s_hat))
                    self.huber_sigma = sigma
                    self.huber_wide = reweight_cv(self.sm, self.sm.values, sigma, hub[1])
                    if self.cov is not None:
                        reweight_cv(self.cov, self.sm.values, sigma, hub[1])
                    self.sm.optimize()
            out = None
            if self.cov is not None:
                try:
                    self.cov.set_values(self.sm.values)
                    out = [(t, self.cov.estimate(t)) for t in self.sm.frames()]
                    self.drift_in_graph = True
                except Exception:  # an indeterminate drift: the ramp's covariances
                    self.cov = None
            if out is None:
                out = [(t, self.sm.estimate(t)) for t in self.sm.frames()]
        except Exception as exc:
            self.fail(f"solve: {type(exc).__name__}: {exc}")
            raise
        seen = self.sm.box_frames()
        for t, est in out:
            widen_unseen(est, t, seen, self.sm.cfg.batch_unseen_sigma)
        return out


def unseen_gap(t: int, seen: list[int]) -> int:
    """Frames from ``t`` to the nearest of ``seen`` (a track's frames with a box, in order; 0
    at one of them; -1 where there is none)."""
    if not seen:
        return -1
    i = int(np.searchsorted(seen, t))
    near = [abs(seen[j] - t) for j in (i - 1, i) if 0 <= j < len(seen)]
    return min(near)


def widen_unseen(est, t: int, seen: dict[int, list[int]], sigma: float | None) -> None:
    """Add ``(sigma k)^2 I`` to the world and relative covariances of every track of ``est``
    (frame t's :class:`~hybrid_vb.smoother.Estimate`, by node) without a box at t, ``k`` its
    :func:`unseen_gap` (``seen``: node -> frames with a box), and note ``(sigma k)^2`` (m^2)
    in ``est.unseen_var`` (the result's ``unseen_variance``); nothing where ``sigma`` is
    None."""
    if sigma is None:
        return
    for n in est.pos_cov:
        k = unseen_gap(t, seen.get(n, []))
        if k <= 0:
            continue
        var = (float(sigma) * k) ** 2
        add = var * np.eye(2)
        est.unseen_var[n] = var
        est.pos_cov[n] = est.pos_cov[n] + add
        if n in est.rel_cov:
            est.rel_cov[n] = est.rel_cov[n] + add


def drift_graph(bcfg: SmootherConfig, intrinsics, camera_height: float,
                image_height: float | None) -> BatchSmoother | None:
    """The batch's covariance graph (``bcfg.batch_drift == "graph"`` with a drift ramp in
    "network" or "covariance" mode; else None): a :class:`BatchSmoother` that builds the same
    factors as the batch graph, its learned priors sharing one drift variable of prior std
    ``bcfg.batch_drift_sigma`` (m per step, the same on every step) or, where that is None,
    ``bcfg.drift_sigma`` on the ramp's own clock
    (:attr:`~hybrid_vb.smoother.WindowSmoother.common_drift`), the speed prior's stds times
    ``bcfg.batch_drift_speed_scale``; never optimised."""
    if bcfg.batch_drift not in ("ramp", "graph", "walk"):
        raise ValueError(f"SmootherConfig.batch_drift must be 'ramp', 'graph' or 'walk', "
                         f"got {bcfg.batch_drift!r}")
    if bcfg.batch_drift == "walk" and bcfg.drift_mode in ("network", "covariance"):
        return walk_graph(bcfg, intrinsics, camera_height, image_height)
    if (bcfg.batch_drift != "graph" or bcfg.drift_sigma is None
            or bcfg.drift_mode not in ("network", "covariance")):
        return None
    cov = BatchSmoother(widened_speed_prior(bcfg, bcfg.batch_drift_speed_scale), intrinsics,
                        camera_height, image_height)
    if bcfg.batch_drift_frame not in ("world", "body"):
        raise ValueError(f"SmootherConfig.batch_drift_frame must be 'world' or 'body', "
                         f"got {bcfg.batch_drift_frame!r}")
    if bcfg.batch_drift_sigma is not None:
        sigma = float(bcfg.batch_drift_sigma)
        if not (np.isfinite(sigma) and sigma > 0):
            raise ValueError(f"SmootherConfig.batch_drift_sigma must be > 0, got {sigma!r}")
        cov.common_drift = (sigma, "steps", bcfg.batch_drift_frame)
    else:
        cov.common_drift = (float(bcfg.drift_sigma),
                            "network" if bcfg.drift_mode == "network" else "steps",
                            bcfg.batch_drift_frame)
    return cov


def walk_graph(bcfg: SmootherConfig, intrinsics, camera_height: float,
               image_height: float | None) -> BatchSmoother:
    """The batch's covariance graph with ``batch_drift == "walk"``: the same factors, the
    learned priors of step t carrying a drift velocity V_t that walks from step to step
    (``drift_mode="graph"``'s variables, :meth:`~hybrid_vb.smoother.WindowSmoother._add_drift`:
    prior std ``batch_drift_sigma`` or ``drift_sigma``, walk ``batch_drift_walk``, m per
    step, or times each step's network ego-motion std with ``batch_drift_walk_clock =
    "network"``, ``hypot(batch_drift_walk_floor, std)`` with a floor in m; the speed prior's
    stds times ``batch_drift_speed_scale``); never optimised."""
    if bcfg.batch_drift_walk_clock not in ("steps", "network"):
        raise ValueError(f"SmootherConfig.batch_drift_walk_clock must be 'steps' or 'network', "
                         f"got {bcfg.batch_drift_walk_clock!r}")
    s0 = bcfg.batch_drift_sigma if bcfg.batch_drift_sigma is not None else bcfg.drift_sigma
    for name, v in (("batch_drift_sigma", s0), ("batch_drift_walk", bcfg.batch_drift_walk)):
        if v is None or not (np.isfinite(v) and v > 0):
            raise ValueError(f"SmootherConfig.{name} must be > 0 with batch_drift='walk', "
                             f"got {v!r}")
    cfg = replace(bcfg, drift_mode="graph", drift_sigma=float(s0),
                  drift_walk=float(bcfg.batch_drift_walk))
    cfg = widened_speed_prior(cfg, bcfg.batch_drift_speed_scale)
    cov = BatchSmoother(cfg, intrinsics, camera_height, image_height)
    cov.walk_clock = bcfg.batch_drift_walk_clock
    floor = float(bcfg.batch_drift_walk_floor)
    if not (np.isfinite(floor) and floor >= 0):
        raise ValueError(f"SmootherConfig.batch_drift_walk_floor must be >= 0 (m), got {floor!r}")
    if floor > 0 and cov.walk_clock != "network":
        raise ValueError("SmootherConfig.batch_drift_walk_floor needs batch_drift_walk_clock="
                         f"'network', got {cov.walk_clock!r}")
    cov.walk_floor = floor
    return cov


def widened_speed_prior(cfg: SmootherConfig, k: float) -> SmootherConfig:
    """``cfg`` with its speed prior's two stds times ``k`` (a covariance graph's; as is
    without a speed prior or with ``k == 1``); ``k`` must be > 0."""
    k = float(k)
    if not (np.isfinite(k) and k > 0):
        raise ValueError(f"SmootherConfig.batch_drift_speed_scale must be > 0, got {k!r}")
    if cfg.speed_prior is None or k == 1.0:
        return cfg
    w, s_stand, mu, s_walk = cfg.speed_prior
    return replace(cfg, speed_prior=(w, k * s_stand, mu, k * s_walk))
