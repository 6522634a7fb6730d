"""The odometry's factors and the window smoother's variables beyond poses and points
(:class:`VariablesMixin`, a base of :class:`~hybrid_vb.smoother.WindowSmoother`): the
odometry's reading of a step (with its yaw-bias variable), and the drift variables of
``drift_mode="graph"`` and of a covariance graph's common drift."""

from __future__ import annotations

import gtsam
import numpy as np

from factors.odometry import (
    make_biased_gyro_factor,
    make_biased_odometry_factor,
    make_gyro_factor,
    make_odometry_factor,
)

from .records import ego_step_std
from .smoother_base import PERSISTENT, bkey, vkey, wkey, xkey
from .smoother_config import Prediction


class VariablesMixin:
    """Odometry factors and extra variables of a :class:`~hybrid_vb.smoother.WindowSmoother`:
    it reads ``cfg``, ``values``, ``drift`` and ``common_drift`` and adds factors through
    ``_add``."""

    def _add_odometry(self, t: int, reading, sigma) -> None:
        r = np.asarray(reading, dtype=np.float64)
        s = np.asarray(sigma, dtype=np.float64)
        if not np.isfinite(r[2]):
            return
        kb = self._bias_key() if self.cfg.odometry_bias_sigma is not None else None
        if np.isfinite(r).all():
            f = (make_odometry_factor(xkey(t - 1), xkey(t), r, s) if kb is None else
                 make_biased_odometry_factor(xkey(t - 1), xkey(t), kb, r, s))
        else:
            f = (make_gyro_factor(xkey(t - 1), xkey(t), float(r[2]), float(s[2])) if kb is None
                 else make_biased_gyro_factor(xkey(t - 1), xkey(t), kb, float(r[2]),
                                              float(s[2])))
        self._add(f, (t - 1, t), live=kb is not None or not np.isfinite(r).all())

    def _bias_key(self) -> int:
        """The odometry's yaw-bias variable (kept for the whole sequence), created with its
        prior on first use."""
        kb = bkey()
        if not self.values.exists(kb):
            self.values.insert(kb, np.zeros(1))
            nm = gtsam.noiseModel.Isotropic.Sigma(1, self.cfg.odometry_bias_sigma)
            self._add(gtsam.PriorFactorVector(kb, np.zeros(1), nm), (PERSISTENT,), live=False)
        return kb

    def odometry_bias(self) -> float:
        """The estimated yaw bias of the odometry (rad per step; 0 without the variable)."""
        kb = bkey()
        return float(self.values.atVector(kb)[0]) if self.values.exists(kb) else 0.0

    def _common_drift_key(self) -> int:
        """The sequence's one drift variable (:attr:`common_drift`), created with its prior
        ``N(0, sigma^2 I)`` on first use."""
        W = wkey()
        if not self.values.exists(W):
            self.values.insert(W, np.zeros(2))
            nm = gtsam.noiseModel.Isotropic.Sigma(2, float(self.common_drift[0]))
            self._add(gtsam.PriorFactorPoint2(W, np.zeros(2), nm), (PERSISTENT,), live=False)
        return W

    def _common_drift_scale(self, pred: Prediction) -> float:
        """How much of the common drift one step carries: its network ego-motion planar std
        (m, :func:`~hybrid_vb.records.ego_step_std`, the "network" ramp's clock) or 1."""
        return ego_step_std(pred.ego_cov) if self.common_drift[1] == "network" else 1.0

    def _add_drift(self, t: int) -> int:
        """The drift velocity of frame t: a random walk from t - 1's, or a fresh prior."""
        V = vkey(t)
        if (t - 1) in self.drift:
            self.values.insert(V, self.values.atPoint2(vkey(t - 1)))
            nm = gtsam.noiseModel.Isotropic.Sigma(2, self.cfg.drift_walk)
            self._add(gtsam.BetweenFactorPoint2(vkey(t - 1), V, np.zeros(2), nm), (t - 1, t),
                      live=False)
        else:
            self.values.insert(V, np.zeros(2))
            nm = gtsam.noiseModel.Isotropic.Sigma(2, self.cfg.drift_sigma)
            self._add(gtsam.PriorFactorPoint2(V, np.zeros(2), nm), (t,), live=False)
        self.drift.add(t)
        return V
