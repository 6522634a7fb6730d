"""The solve and the read-out of the window smoother (:class:`SolveMixin`, a base of
:class:`~hybrid_vb.smoother.WindowSmoother`): Gauss-Newton over the window with the
Levenberg-Marquardt fallback, the joint marginal covariance of the newest frame's nodes, and
the estimates, poses and points read from the current values. By default that marginal comes
from the root clique of the last elimination where one root clique holds all of the newest
frame's nodes (the linearisation point before the last step), else from the graph linearised
at the final values; ``SmootherConfig.cov_at_final`` always takes the final values."""

from __future__ import annotations

import gtsam
import numpy as np

from . import geometry as geo
from .smoother_base import SmootherFailure, _key_dim, pkey, vkey, xkey
from .smoother_config import Estimate


class SolveMixin:
    """Optimisation and read-out of a :class:`~hybrid_vb.smoother.WindowSmoother`: it reads
    ``cfg``, ``values``, ``tracks``, ``drift`` and ``graph()`` and keeps the Bayes tree of the
    last elimination in ``_bt`` / ``_bt_keys`` (None when the window has changed since), its
    linearisation point in ``_bt_at``.
    ``cov_read`` says where the last :meth:`_joint_cov` read its marginal: ``"root"`` (the
    root clique of that elimination, at its linearisation point) or ``"final"`` (the graph
    linearised at the current values)."""

    #: the largest entry of the last Gauss-Newton step of the last solve (m or rad)
    last_step: float = 0.0
    #: where the last joint marginal was read: "root" or "final" ("" before any read)
    cov_read: str = ""

    # ------------------------------------------------------------------ optimisation
    def newest_keys(self) -> list[int]:
        t = max(self.tracks)
        return [xkey(t)] + [pkey(t, n) for n in self.tracks[t]]

    def optimize(self) -> float:
        """Gauss-Newton; returns the final graph error.

        Each iteration eliminates the linearised graph once, with the newest frame's nodes
        ordered last (COLAMD otherwise, the ordering computed once per call). The Bayes tree
        of the last elimination is kept: where one root clique holds all of those nodes,
        :meth:`_joint_cov` reads their joint marginal there, i.e. at the linearisation point
        before the last step, not at the values the call returns (unless
        ``cfg.cov_at_final``; where the nodes are split over cliques, it linearises at the
        final values). The iterations stop when the largest step entry is below
        ``step_tol``; as in ISAM2 no error is evaluated in between, only before and after: if
        the error has grown, damped (Levenberg-Marquardt) steps from the start replace the
        Gauss-Newton ones (no Bayes tree is then kept).
        Raises :class:`SmootherFailure` on an indeterminate system or non-finite values; the
        window then keeps the values of before the call.
        """
        g = self.graph()
        v0 = v = self.values
        keys = self.newest_keys()
        self._bt = None
        try:
            err0 = g.error(v0)
            gfg = g.linearize(v)
            ordering = gtsam.Ordering.ColamdConstrainedLastGaussianFactorGraph(gfg, keys)
            for it in range(self.cfg.max_iters):
                bt = gfg.eliminateMultifrontal(ordering)
                self._bt, self._bt_keys, self._bt_at = bt, keys, v  # v: its linearisation point
                delta = bt.optimize()
                v = v.retract(delta)
                self.iterations = it + 1
                self.last_step = _max_abs(delta)
                if self.last_step < self.cfg.step_tol or it + 1 == self.cfg.max_iters:
                    break
                gfg = g.linearize(v)
            err = g.error(v)
            if not (np.isfinite(err) and err <= err0 * (1 + 1e-9)):
                v, err = self._damped(g, v0, err0)
                self._bt = None
        except (RuntimeError, IndexError, ValueError) as exc:
            # gtsam's IndeterminantLinearSystem arrives as a RuntimeError; a key missing from
            # the linear system as an IndexError (map::at)
            self._bt = None
            raise SmootherFailure(_short(exc)) from None
        if not np.isfinite(err):
            raise SmootherFailure("non-finite graph error")
        self.values = v
        return err

    def _damped(self, g, v, err):
        """Levenberg-Marquardt steps from ``v`` (the rare fallback when Gauss-Newton fails)."""
        lam = 1e-3
        for _ in range(3 * self.cfg.max_iters):
            gfg = g.linearize(v)
            for k in v.keys():
                d = _key_dim(k)
                gfg.add(gtsam.JacobianFactor(k, np.sqrt(lam) * np.eye(d), np.zeros(d),
                                             gtsam.noiseModel.Unit.Create(d)))
            new = v.retract(gfg.optimize())
            new_err = g.error(new)
            if np.isfinite(new_err) and new_err <= err:
                converged = err - new_err <= 1e-6 * max(err, 1e-12)
                v, err, lam = new, new_err, lam * 0.1
                if converged:
                    break
            else:
                lam *= 100.0
        return v, err

    # ------------------------------------------------------------------ read-out
    def _joint_cov(self, keys: list[int]) -> np.ndarray:
        """Joint marginal covariance of ``keys`` (in order). By default from the root clique
        of the last elimination when these are the newest frame's keys and one root clique
        holds them all (a root clique's conditional is the joint density of its variables, so
        their covariance is a block of its inverse information): the marginal at that
        elimination's linearisation point, the values before the last Gauss-Newton step.
        Otherwise (the newest frame's nodes split over cliques, no kept Bayes tree, another
        frame's keys, or ``cfg.cov_at_final``) by a dedicated elimination of the graph
        linearised at the current (final) values, as ``gtsam.Marginals`` there. Sets
        :attr:`cov_read` to ``"root"`` or ``"final"``."""
        bt = (self._bt if getattr(self, "_bt_keys", None) == keys and not self.cfg.cov_at_final
              else None)
        if bt is not None:
            for clique in bt.roots():
                cond = clique.conditional()
                ck = list(cond.keys())
                if set(keys) <= set(ck):
                    R = _whitened_R(cond)
                    info = R.T @ R
                    idx = _reorder(ck, keys)
                    self.cov_read = "root"
                    return np.linalg.inv(info)[np.ix_(idx, idx)]
        self.cov_read = "final"
        gfg = self.graph().linearize(self.values)
        bn = gfg.marginalMultifrontalBayesNet(gtsam.Ordering(keys))
        R, _ = bn.matrix()
        return np.linalg.inv(R.T @ R)

    def estimate(self, t: int) -> Estimate:
        """Values and joint-marginal covariances (world axes) of frame t's nodes."""
        X = xkey(t)
        tracks = self.tracks[t]
        keys = [X] + [pkey(t, n) for n in tracks]
        try:
            cov = self._joint_cov(keys)
        except (RuntimeError, IndexError, ValueError, np.linalg.LinAlgError) as exc:
            raise SmootherFailure(_short(exc)) from None
        if not np.all(np.isfinite(cov)):
            raise SmootherFailure("non-finite marginal covariance")
        pose = self.values.atPose2(X)
        cam = np.array([pose.x(), pose.y(), pose.theta()])
        est = Estimate(cam=cam, cam_cov=geo.rotate_cov_world(cov[:3, :3], cam[2]))
        c, s = np.cos(cam[2]), np.sin(cam[2])
        Rt = np.array([[c, s], [-s, c]])
        for i, n in enumerate(tracks):
            sl = slice(3 + 2 * i, 5 + 2 * i)
            p = self.values.atPoint2(pkey(t, n))
            est.pos[n] = np.asarray(p, dtype=np.float64)
            est.pos_cov[n] = cov[sl, sl]
            a, b = Rt @ (p - cam[:2])
            J = np.zeros((2, 5))  # d(transformTo)/d(pose tangent, point)
            J[:, :3] = [[-1.0, 0.0, b], [0.0, -1.0, -a]]
            J[:, 3:] = Rt
            idx = np.r_[0:3, sl]
            est.rel_cov[n] = J @ cov[np.ix_(idx, idx)] @ J.T
            if n in self._seen.get(t, ()):
                if self.cfg.rel_seen_scale != 1.0:
                    est.rel_cov[n] = self.cfg.rel_seen_scale * est.rel_cov[n]
                if self.cfg.rel_range_px > 0.0:
                    add = range_variance(np.array([a, b]), self.K[1, 1], self.cam_h,
                                         self.cfg.rel_range_px)
                    est.rel_cov[n] = est.rel_cov[n] + add
                    if self.cfg.rel_range_world:
                        est.pos_cov[n] = est.pos_cov[n] + Rt.T @ add @ Rt
            elif self.cfg.rel_unseen_scale != 1.0:
                est.rel_cov[n] = self.cfg.rel_unseen_scale * est.rel_cov[n]
        return est

    def drift_velocity(self, t: int) -> np.ndarray:
        """The drift velocity V of frame t (zero without a drift variable), world frame."""
        if t in self.drift:
            return np.asarray(self.values.atPoint2(vkey(t)), dtype=np.float64)
        return np.zeros(2)

    def pose(self, t: int) -> np.ndarray:
        p = self.values.atPose2(xkey(t))
        return np.array([p.x(), p.y(), p.theta()])

    def point(self, t: int, n: int) -> np.ndarray:
        return np.asarray(self.values.atPoint2(pkey(t, n)), dtype=np.float64)


def range_variance(rel, fy, camera_height, px: float) -> np.ndarray:
    """The range term of a seen track's covariance (``SmootherConfig.rel_range_px``).

    ``rel`` (..., 2) m: the track relative to the camera's ground frame (x forward, y left);
    ``fy`` px and ``camera_height`` m (scalars or (...,)); ``px``: the term's size in pixels
    of the foot row. Returns (..., 2, 2) m^2 in that frame: ``s^2 u u^T`` along the viewing
    ray ``u = rel / |rel|``, ``s = px |rel| max(x, 0) / (fy h)`` (a foot row moved by one pixel
    moves the ground point by ``x^2 / (fy h)`` in depth, by ``|rel| x / (fy h)`` along the
    ray); zero at the camera."""
    rel = np.asarray(rel, dtype=np.float64)
    r = np.linalg.norm(rel, axis=-1)
    s = px * r * np.maximum(rel[..., 0], 0.0) / (np.asarray(fy, float) * np.asarray(
        camera_height, float))
    u = rel / np.where(r > 0, r, 1.0)[..., None]
    return (s ** 2)[..., None, None] * u[..., :, None] * u[..., None, :]


def _max_abs(delta: gtsam.VectorValues) -> float:
    v = np.asarray(delta.vector())
    return float(np.max(np.abs(v))) if v.size else 0.0


def _whitened_R(cond) -> np.ndarray:
    """The conditional's frontal R, whitened by its noise model when it has one."""
    R = np.asarray(cond.R())
    model = cond.get_model()
    if model is not None:
        try:
            sig = np.asarray(model.sigmas()).ravel()
            if sig.size == R.shape[0] and np.all(sig > 0):
                R = R / sig[:, None]
        except AttributeError:
            pass
    return R


def _reorder(cond_keys: list[int], keys: list[int]) -> np.ndarray:
    """Indices into the conditional's variable layout that put ``keys`` in order."""
    offsets, off = {}, 0
    for k in cond_keys:
        offsets[k] = off
        off += _key_dim(k)
    return np.concatenate([np.arange(offsets[k], offsets[k] + _key_dim(k)) for k in keys])


def _short(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text[:160]
