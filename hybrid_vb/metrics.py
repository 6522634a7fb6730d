"""The paper's metrics, as FORMAT.md defines them, in the estimator's world frame.

Ground truth is first moved into the first camera's frame (``T_gt[0]^-1 * ...``). Everything is
evaluated where a box was observed:

- ``dx`` (m): mean ``|p_est - p_gt|`` over observed (t, n), all frames.
- ``dx_rel`` (m): mean ``|T_est[t-1]^-1 p_est[t] - T_gt[t-1]^-1 p_gt[t]|`` over observed
  (t >= 1, n); the one-step protocol uses ``T_gt[t-1]`` on both sides.
- ``dt`` (m): mean ``|c_est[t] - c_gt[t]|`` over t >= 1 (camera position).
- ``dr`` (rad): mean ``|wrap(dyaw_est[t] - dyaw_gt[t])|`` over t >= 1; one-step measures
  ``dyaw_est[t]`` from the ground-truth yaw of t - 1.
- ``nees``: ``e^T Sigma^-1 e`` per observed position; ``in95`` = share with NEES <= 5.991
  (chi-square, 2 dof, 95 %). The camera gets the same for its position over t >= 1
  (``camera_in95``, 2 dof, the position block of its covariance) and its yaw (``yaw_in95``,
  1 dof: ``e^2 / var <= 3.841``), not part of FORMAT.md's metrics. An estimated entry whose
  covariance is not finite and positive definite has no 95 % region to be inside: its NEES is
  ``inf`` (outside; counted in ``n_bad_cov`` / ``n_bad_camera_cov``, left out of
  ``nees_mean``), never dropped. A covariance array that is NaN throughout is no covariance
  at all (an estimator without them): no NEES, as when none is given.

An observed entry whose ``gt_positions`` is NaN (a tracker's false track: a box with no person
behind it, FORMAT.md) has no truth to compare with: it is left out of every pedestrian metric
(``dx``, ``dx_rel``, NEES) and is not counted as a missing estimate; ``n_no_truth`` counts such
entries (``n_observed`` still counts every observed entry).

:func:`error_terms` returns the per-entry terms of one sequence; :func:`summarize` pools the
terms of any number of sequences (means over all pooled entries, not means of means).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import geometry as geo
from .sequence import Sequence

CHI2_95_2DOF = 5.991464547107979
CHI2_95_1DOF = 3.841458820694124
METRIC_KEYS = ("dx", "dx_rel", "dr", "dt", "in95")


@dataclass
class ErrorTerms:
    """Per-entry error terms of one sequence (1-D arrays, pooled by :func:`summarize`)."""

    dx: np.ndarray
    dx_rel: np.ndarray
    dt: np.ndarray
    dr: np.ndarray
    nees: np.ndarray = field(default_factory=lambda: np.zeros(0))
    camera_nees: np.ndarray = field(default_factory=lambda: np.zeros(0))  # position, 2 dof
    yaw_nees: np.ndarray = field(default_factory=lambda: np.zeros(0))  # 1 dof
    n_observed: int = 0  # observed (t, n) entries
    n_missing: int = 0  # observed entries with ground truth but without an estimate (not in dx)
    n_no_truth: int = 0  # observed entries without ground truth (false tracks; not in dx)
    n_bad_cov: int = 0  # scored positions whose covariance is not finite PD (NEES inf)
    n_bad_camera_cov: int = 0  # camera frames (t >= 1) of which a block is not (NEES inf)


def gt_in_first_camera(seq: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth ``(camera (T, 3), positions (T, N, 2))`` moved into the first camera frame."""
    if not seq.has_ground_truth:
        raise ValueError("the sequence has no gt_camera / gt_positions")
    cam = geo.poses_in_first_frame(seq.gt_camera)
    pos = geo.transform_to(seq.gt_camera[0], seq.gt_positions)
    return cam, pos


def error_terms(seq: Sequence, camera: np.ndarray, positions: np.ndarray, protocol: str,
                positions_cov: np.ndarray | None = None,
                camera_cov: np.ndarray | None = None) -> ErrorTerms:
    """Error terms of an estimate of ``seq``.

    ``camera (T, 3)``, ``positions (T, N, 2)`` in the estimator's frame; covariances in world
    axes ``(T, N, 2, 2)`` / ``(T, 3, 3)`` (optional; NEES needs them). ``protocol`` is
    ``"rollout"`` or ``"one-step"``.
    """
    if protocol not in ("rollout", "one-step"):
        raise ValueError(f"unknown protocol '{protocol}'")
    cam_gt, pos_gt = gt_in_first_camera(seq)
    obs = seq.observed
    gt_ok = np.isfinite(pos_gt[..., 0])  # NaN where observed: a false track, no truth
    est_ok = np.isfinite(positions[..., 0])
    use = obs & gt_ok & est_ok
    dx = np.linalg.norm(positions - pos_gt, axis=-1)[use]

    prev_est = cam_gt[:-1] if protocol == "one-step" else camera[:-1]
    rel_est = geo.transform_to(prev_est[:, None, :], positions[1:])
    rel_gt = geo.transform_to(cam_gt[:-1, None, :], pos_gt[1:])
    use_rel = use[1:] & np.isfinite(prev_est[:, :1])
    dx_rel = np.linalg.norm(rel_est - rel_gt, axis=-1)[use_rel]

    cam_ok = np.isfinite(camera[1:, 0])
    dt = np.linalg.norm(camera[1:, :2] - cam_gt[1:, :2], axis=-1)[cam_ok]
    dyaw_est = geo.wrap_angle(camera[1:, 2] - prev_est[:, 2])
    dyaw_gt = geo.wrap_angle(cam_gt[1:, 2] - cam_gt[:-1, 2])
    dr = np.abs(geo.wrap_angle(dyaw_est - dyaw_gt))[cam_ok & np.isfinite(prev_est[:, 2])]

    terms = ErrorTerms(dx=dx, dx_rel=dx_rel, dt=dt, dr=dr, n_observed=int(obs.sum()),
                       n_missing=int((obs & gt_ok & ~est_ok).sum()),
                       n_no_truth=int((obs & ~gt_ok).sum()))
    if _given(positions_cov):
        terms.nees = position_nees(positions - pos_gt, positions_cov, use)
        terms.n_bad_cov = int(np.isinf(terms.nees).sum())
    if _given(camera_cov):
        e = camera[1:] - cam_gt[1:]
        e[:, 2] = geo.wrap_angle(e[:, 2])
        terms.camera_nees = _nees(e[:, :2], camera_cov[1:, :2, :2], cam_ok)
        terms.yaw_nees = _nees(e[:, 2:], camera_cov[1:, 2:, 2:], cam_ok)
        terms.n_bad_camera_cov = int((np.isinf(terms.camera_nees)
                                      | np.isinf(terms.yaw_nees)).sum())
    return terms


def _given(cov: np.ndarray | None) -> bool:
    """Whether ``cov`` holds covariances: not None, and not NaN throughout (what an
    estimator without covariances writes)."""
    return cov is not None and not np.isnan(cov).all()


def position_nees(err: np.ndarray, cov: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """NEES ``e^T Sigma^-1 e`` of ``err [..., 2]`` with ``cov [..., 2, 2]`` where ``mask``
    (and ``err`` is finite); ``inf`` where the covariance is not finite and positive definite
    (no 95 % region: outside it)."""
    return _nees(err, cov, mask)


def _nees(err: np.ndarray, cov: np.ndarray, mask: np.ndarray) -> np.ndarray:
    sel = mask & np.isfinite(err).all(axis=-1)
    e, C = err[sel], cov[sel]
    out = np.full(e.shape[0], np.inf)
    good = np.isfinite(C).all(axis=(-1, -2))
    try:
        L = np.linalg.cholesky(C[good])
    except np.linalg.LinAlgError:
        good[good] = [_is_pd(c) for c in C[good]]
        L = np.linalg.cholesky(C[good])
    if L.shape[0]:
        z = np.linalg.solve(L, e[good][..., None])[..., 0]
        out[good] = np.sum(z * z, axis=-1)
    return out


def _is_pd(c: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(c)
        return True
    except np.linalg.LinAlgError:
        return False


def summarize(terms: list[ErrorTerms] | ErrorTerms) -> dict[str, float]:
    """Pooled metrics over one or several sequences' terms."""
    if isinstance(terms, ErrorTerms):
        terms = [terms]

    def pooled(name):
        v = np.concatenate([getattr(t, name) for t in terms]) if terms else np.zeros(0)
        return v

    out: dict[str, float] = {}
    for k in ("dx", "dx_rel", "dt", "dr"):
        v = pooled(k)
        out[k] = float(v.mean()) if v.size else float("nan")
    nees = pooled("nees")
    out["in95"] = float((nees <= CHI2_95_2DOF).mean()) if nees.size else float("nan")
    fin = nees[np.isfinite(nees)]  # NEES inf (no PD covariance): in in95, not in the mean
    out["nees_mean"] = float(fin.mean()) if fin.size else float("nan")
    cn = pooled("camera_nees")
    out["camera_in95"] = float((cn <= CHI2_95_2DOF).mean()) if cn.size else float("nan")
    yn = pooled("yaw_nees")
    out["yaw_in95"] = float((yn <= CHI2_95_1DOF).mean()) if yn.size else float("nan")
    out["n_observed"] = int(sum(t.n_observed for t in terms))
    out["n_missing"] = int(sum(t.n_missing for t in terms))
    out["n_no_truth"] = int(sum(t.n_no_truth for t in terms))
    out["n_bad_cov"] = int(sum(t.n_bad_cov for t in terms))
    out["n_bad_camera_cov"] = int(sum(t.n_bad_camera_cov for t in terms))
    out["n_sequences"] = len(terms)
    return out


def ratio_interval(a: list[ErrorTerms], b: list[ErrorTerms], key: str, resamples: int = 2000,
                   seed: int = 0, level: float = 0.95) -> tuple[float, float, float]:
    """Pooled ``key`` of ``a`` over that of ``b`` (paired: ``a[i]`` and ``b[i]`` are two
    estimates of sequence i), with a percentile interval from a paired bootstrap over the
    sequences (``resamples`` draws of as many sequences with replacement, seeded).

    Returns ``(ratio, low, high)``; the pooled mean is a ratio of sums, so each sequence counts
    by its number of entries, as in :func:`summarize`.
    """
    if len(a) != len(b) or not a:
        raise ValueError("ratio_interval needs two equally long, non-empty lists of terms")
    sa = np.array([getattr(t, key).sum() for t in a])
    sb = np.array([getattr(t, key).sum() for t in b])
    na = np.array([getattr(t, key).size for t in a], dtype=float)
    nb = np.array([getattr(t, key).size for t in b], dtype=float)

    def ratio(idx):
        den = sb[idx].sum(-1) / np.maximum(nb[idx].sum(-1), 1)
        return sa[idx].sum(-1) / np.maximum(na[idx].sum(-1), 1) / den

    point = float(ratio(np.arange(len(a))))
    rng = np.random.default_rng(seed)
    draws = ratio(rng.integers(0, len(a), size=(resamples, len(a))))
    q = (1 - level) / 2
    return point, float(np.quantile(draws, q)), float(np.quantile(draws, 1 - q))


def per_sequence(a: list[ErrorTerms], b: list[ErrorTerms], key: str) -> dict[str, float]:
    """The per-sequence view beside the pooled means (where one long sequence that diverged
    can decide a pooled mean): each sequence's own mean ``key`` (m), then over the sequences
    that have entries in both ``a`` and ``b`` (paired lists, as :func:`ratio_interval`):
    ``median_a`` / ``median_b`` the medians of those means, ``a_below`` the number of
    sequences on which ``a``'s mean is below ``b``'s, ``n`` how many were compared, and
    ``ratio_without_worst`` the pooled ratio ``a / b`` once the sequence contributing most to
    ``a``'s summed error is left out (NaN with fewer than two sequences)."""
    if len(a) != len(b):
        raise ValueError("per_sequence needs two equally long lists of terms")
    ok = [i for i in range(len(a)) if getattr(a[i], key).size and getattr(b[i], key).size]
    ma = np.array([getattr(a[i], key).mean() for i in ok])
    mb = np.array([getattr(b[i], key).mean() for i in ok])
    out = {"n": len(ok), "median_a": float(np.median(ma)) if ok else float("nan"),
           "median_b": float(np.median(mb)) if ok else float("nan"),
           "a_below": int((ma < mb).sum()), "ratio_without_worst": float("nan")}
    if len(ok) >= 2:
        sa = np.array([getattr(a[i], key).sum() for i in ok])
        na = np.array([getattr(a[i], key).size for i in ok], dtype=float)
        sb = np.array([getattr(b[i], key).sum() for i in ok])
        nb = np.array([getattr(b[i], key).size for i in ok], dtype=float)
        keep = np.arange(len(ok)) != int(np.argmax(sa))
        out["ratio_without_worst"] = float((sa[keep].sum() / na[keep].sum())
                                           / (sb[keep].sum() / nb[keep].sum()))
    return out
