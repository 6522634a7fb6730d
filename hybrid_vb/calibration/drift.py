"""The drift fit: the hybrid rollout's position errors and covariances on each val camera,
in95 with the drift term added, and the bisection for the ``drift_sigma`` that brings the val
cameras to the target: every camera (the smallest sigma for the worst one) or all of them
pooled. The ramp's clock is the frame index (``drift_mode="covariance"``) or the network's
summed ego-motion std (``"network"``, :func:`hybrid_vb.records.drift_variance`). The camera
yaw's drift term (:func:`fit_yaw_drift`, :func:`hybrid_vb.records.yaw_drift_variance`) is
fitted the same way on the camera's yaw errors (1 dof), clocked by the summed network yaw std."""

from __future__ import annotations

import numpy as np

from .. import geometry as geo
from ..hybrid import run_rollout
from ..metrics import gt_in_first_camera
from ..sequence import Sequence
from ..smoother import SmootherConfig
from .candidates import Groups
from .noise import CHI2_95


def _sequence_residuals(model, seq: Sequence, base: SmootherConfig, smooth_states: bool,
                        mode: str):
    r = run_rollout(model, seq, base, smooth_states)
    cam, pos = gt_in_first_camera(seq)
    if mode == "yaw":  # the camera's yaw from frame 1: error (rad), variance, clock (rad)
        e = geo.wrap_angle(r.camera[1:, 2] - cam[1:, 2])
        v, clock = r.camera_cov[1:, 2, 2], r.yaw_std_sum[1:]
        ok = np.isfinite(e) & np.isfinite(v) & (v > 0) & np.isfinite(clock)
        return e[ok, None], v[ok, None, None], clock[ok].astype(np.float64)
    ok = seq.observed & np.isfinite(r.positions[..., 0]) & np.isfinite(pos[..., 0])
    frames = np.nonzero(ok)[0]
    clock = frames if mode == "covariance" else r.ego_std_sum[frames]
    return (r.positions - pos)[ok], r.positions_cov[ok], clock.astype(np.float64)


def _pool_setup(model, groups, cfg: dict, smooth_states: bool, mode: str) -> dict:
    return {"model": model, "groups": groups, "cfg": SmootherConfig.from_dict(cfg),
            "smooth_states": smooth_states, "mode": mode}


def _pool_task(state: dict, task: tuple[int, int]):
    gi, si = task
    return _sequence_residuals(state["model"], state["groups"][gi][1][si], state["cfg"],
                               state["smooth_states"], state["mode"])


def drift_residuals(model, seqs: list[Sequence], cfg: SmootherConfig,
                    smooth_states: bool, mode: str = "covariance"
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Errors (M, 2), smoother covariances without drift (M, 2, 2) and the ramp's clock (M,)
    of every observed position of a hybrid rollout over ``seqs``: the frame index
    (``mode="covariance"``) or the network's summed ego-motion std at that frame, m
    (``"network"``)."""
    return group_residuals(model, [("", seqs)], cfg, smooth_states, mode)[0]


def group_residuals(model, groups: Groups, cfg: SmootherConfig, smooth_states: bool,
                    mode: str = "covariance", jobs=1) -> list[tuple[np.ndarray, ...]]:
    """:func:`drift_residuals` of each group, one task per sequence over ``jobs`` (worker
    processes or a :class:`hybrid_vb.parallel.Backend`; one torch thread each, as serially)."""
    import torch

    from .. import parallel
    from ..errors import HybridVBError

    if mode not in ("covariance", "network", "yaw"):
        raise ValueError(f"drift mode must be 'covariance', 'network' or 'yaw', got {mode!r}")
    base = SmootherConfig(**{**cfg.to_dict(), **({"yaw_drift_sigma": None} if mode == "yaw"
                                                 else {"drift_sigma": None})})
    tasks = [(gi, si) for gi, (_, seqs) in enumerate(groups) for si in range(len(seqs))]
    parts: dict[int, list] = {gi: [] for gi in range(len(groups))}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for i, v in parallel.run(_pool_task, tasks, jobs, setup=_pool_setup,
                                 setup_args=(model, groups, base.to_dict(), smooth_states, mode),
                                 ordered=True):
            if isinstance(v, parallel.TaskFailure):
                raise HybridVBError(f"drift residuals failed: {v.message}")
            parts[tasks[i][0]].append(v)
    finally:
        torch.set_num_threads(threads)
    out = []
    for gi in range(len(groups)):
        p = parts[gi]
        if not p:
            k = 1 if mode == "yaw" else 2
            out.append((np.zeros((0, k)), np.zeros((0, k, k)), np.zeros(0)))
            continue
        out.append(tuple(np.concatenate([x[k] for x in p]) for k in range(3)))
    return out


def in95_with_drift(E, C, F, sigma: float) -> float:
    """Share of NEES <= chi2_95(k) when each covariance (k = 2: positions; k = 1: the yaw)
    grows by ``(F sigma)^2 I`` (``F``: the ramp's clock of each entry,
    :func:`drift_residuals`)."""
    k = E.shape[1]
    cov = C + ((F * sigma) ** 2)[:, None, None] * np.eye(k)
    nees = np.einsum("ni,nij,nj->n", E, np.linalg.inv(cov), E)
    return float(np.mean(nees <= CHI2_95[k]))


def _bisect_drift(E, C, F, target: float, bounds) -> float | None:
    if in95_with_drift(E, C, F, 0.0) >= target:
        return None
    lo, hi = np.log(bounds[0]), np.log(bounds[1])
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if in95_with_drift(E, C, F, float(np.exp(mid))) < target:
            lo = mid
        else:
            hi = mid
    return float(np.exp(hi))


def _pooled(residuals) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The groups' residuals ``(E, C, F)`` as one group."""
    return tuple(np.concatenate([r[i] for r in residuals]) for i in range(3))


def drift_for_groups(residuals: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                     target: float = 0.93, bounds=(1e-4, 1.0), rule: str = "worst"
                     ) -> float | None:
    """The smallest ``drift_sigma`` giving in95 >= ``target`` on every group of residuals
    ``(E, C, F)`` (:func:`drift_residuals`; ``rule="worst"``: the largest of the per-group
    bisections) or on all of them pooled (``rule="pooled"``); None where the target is
    reached without drift."""
    if rule not in ("worst", "pooled"):
        raise ValueError(f"rule must be 'worst' or 'pooled', got {rule!r}")
    if rule == "pooled":
        residuals = [_pooled(residuals)]
    sig = [_bisect_drift(E, C, F, target, bounds) for E, C, F in residuals if E.shape[0]]
    sig = [x for x in sig if x is not None]
    return max(sig) if sig else None


def _report(groups: Groups, res, sigma: float | None, log, what: str, metric: str,
            entries: str) -> dict:
    """Per camera, in95 of the residuals ``res`` without and with ``sigma`` (logged), and
    pooled with it: the report of a drift fit."""
    per = []
    for (name, _), (E, C, F) in zip(groups, res):
        per.append({"camera": name, "n": int(E.shape[0]),
                    "in95_without": in95_with_drift(E, C, F, 0.0),
                    "in95_with": in95_with_drift(E, C, F, sigma or 0.0)})
        log(f"  {what} on {name}: val {metric} {per[-1]['in95_without']:.3f} -> "
            f"{per[-1]['in95_with']:.3f} ({E.shape[0]} {entries})")
    return {"per_camera": per, "in95_pooled": in95_with_drift(*_pooled(res), sigma or 0.0)}


def fit_drift(model, groups: Groups, cfg: SmootherConfig, smooth_states: bool,
              target: float | None = None, bounds=None, log=print,
              mode: str = "covariance", rule: str | None = None, jobs=1):
    """``drift_sigma`` for the drift ramp ``mode`` (:func:`drift_residuals`) on the val
    cameras ``groups``: with ``rule="worst"`` (the default of ``mode="covariance"``, target
    0.93) the worst camera reaches the target, as in
    :func:`choose_camera_and_feedback`; with ``rule="pooled"`` (the default of
    ``"network"``, target 0.95) all cameras together do. The drift leaves the estimate alone,
    so one hybrid run per camera gives the residuals and the bisection runs on them alone.
    ``jobs``: worker processes for the runs. Returns ``(sigma, report)``."""
    rule = rule or ("worst" if mode == "covariance" else "pooled")
    # m per step (covariance) or a multiple of the network's own std (network)
    bounds = bounds or ((1e-4, 1.0) if mode == "covariance" else (1e-3, 100.0))
    target = target if target is not None else (0.93 if rule == "worst" else 0.95)
    res = group_residuals(model, groups, cfg, smooth_states, mode, jobs)
    sigma = drift_for_groups(res, target, bounds, rule)
    rep = {"target": target, "mode": mode, "rule": rule,
           **_report(groups, res, sigma, log, "drift", "in95", "observed positions")}
    unit = "m/step" if mode == "covariance" else "x the summed network ego std"
    log(f"drift ({mode}) {sigma if sigma is None else round(sigma, 4)} {unit} (in95 "
        f"{'of the worst camera' if rule == 'worst' else 'pooled'} >= {target}; pooled "
        f"{rep['in95_pooled']:.3f})")
    return sigma, rep


def fit_yaw_drift(model, groups: Groups, cfg: SmootherConfig, smooth_states: bool,
                  target: float = 0.95, log=print, jobs=1):
    """``yaw_drift_sigma`` (:func:`~hybrid_vb.records.yaw_drift_variance`) for which the
    camera yaws of one hybrid rollout per sequence of the val cameras ``groups``, all pooled,
    fall inside their 95 % interval at ``target`` (frames t >= 1; 1 dof). Like the position
    ramp, it leaves the estimate alone, so the bisection runs on one run's residuals. Returns
    ``(sigma, report)``."""
    res = group_residuals(model, groups, cfg, smooth_states, "yaw", jobs)
    sigma = drift_for_groups(res, target, (1e-3, 100.0), "pooled")
    rep = {"target": target, "rule": "pooled",
           **_report(groups, res, sigma, log, "yaw drift", "yaw in95", "frames")}
    log(f"yaw drift {sigma if sigma is None else round(sigma, 4)} x the summed network yaw "
        f"std (yaw in95 pooled {rep['in95_pooled']:.3f}, target {target})")
    return sigma, rep
