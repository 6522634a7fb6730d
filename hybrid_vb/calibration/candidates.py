"""Val-accuracy candidates: the hybrid rollout's and the network's own (refine-off) metrics per
val camera, the worst-camera ratio that scores a candidate, the candidate runs themselves
(:func:`candidate_metrics`, in worker processes or on Ray through the module-level
:func:`_pool_setup` / :func:`_pool_task`), the grids, and the two choices made on them: the
within-frame correlation and the camera prior with the feedback mode."""

from __future__ import annotations

import numpy as np

from ..errors import HybridVBError
from ..hybrid import run_rollout
from ..sequence import Sequence
from ..smoother import SmootherConfig
from .noise import within_frame_correlation

# (translation, yaw) multiples of the data's RMS; a yaw multiple of None leaves the yaw free
# (sigma YAW_FREE); None alone: no camera prior
CAMERA_PRIOR_GRID = (None,) + tuple((mt, my) for mt in (0.35, 0.5, 1.0)
                                    for my in (0.35, 1.0, None))
YAW_FREE = 10.0  # rad per step: a yaw change the prior does not resist
FEEDBACK_MODES = ("refined", "network")

Groups = list[tuple[str, list[Sequence]]]


GRID_SCALE = (0.35, 1.0)
GRID_ACCEL = (1.0, 4.0, 20.0)


# which learned-prior kinds get the measured within-frame correlation (chosen on val)
CORRELATION_KINDS = ((), ("vel",), ("rel",), ("rel", "vel"))


def _mul(scale, m: float):
    return tuple(float(x) * m for x in scale) if isinstance(scale, (tuple, list)) else scale * m


def rollout_metrics(model, seqs: list[Sequence], cfg: SmootherConfig,
                    smooth_states: bool = False) -> dict[str, float]:
    """Pooled metrics (:func:`hybrid_vb.metrics.summarize`) of the hybrid rollout over
    ``seqs`` with ``cfg``: what every val choice of the calibration compares."""
    from ..metrics import error_terms, summarize

    terms = []
    for seq in seqs:
        run = run_rollout(model, seq, cfg, smooth_states)
        terms.append(error_terms(seq, run.camera, run.positions, "rollout"))
    return summarize(terms)


def refine_off_metrics(model, groups: Groups, smooth_states: bool = False) -> list[dict]:
    """Per group, the pooled metrics of the network's own rollout (refine-off)."""
    from ..metrics import error_terms, summarize
    from ..model.rollout import rollout_sequences

    out = []
    for _, seqs in groups:
        terms = []
        for seq in seqs:
            r = rollout_sequences(model, [seq], smooth_states)[0]
            terms.append(error_terms(seq, r["camera"], r["positions"], "rollout"))
        out.append(summarize(terms))
    return out


def worst_ratio(on: list[dict], off: list[dict]) -> float:
    """``max`` over groups of ``dx_on / dx_off`` and ``dt_on / dt_off``: below 1 when
    refine-on beats refine-off on both errors on every camera. The lower, the better."""
    r = [m_on[k] / max(m_off[k], 1e-9) for m_on, m_off in zip(on, off) for k in ("dx", "dt")]
    return float(max(r))


def _camera_sigma(mult, sigma_data) -> tuple[float, float, float] | None:
    if mult is None:
        return None
    mt, my = mult
    return (sigma_data[0] * mt, sigma_data[1] * mt,
            YAW_FREE if my is None else sigma_data[2] * my)


def _pool_setup(model, groups: Groups, smooth_states: bool) -> dict:
    return {"model": model, "groups": groups, "smooth_states": smooth_states}


def _pool_task(state: dict, task: tuple[dict, int]) -> dict[str, float]:
    cfg, gi = task
    return rollout_metrics(state["model"], state["groups"][gi][1], SmootherConfig.from_dict(cfg),
                           state["smooth_states"])


def candidate_metrics(model, groups: Groups, trials: list[SmootherConfig], smooth_states: bool,
                      jobs=1):
    """Yield, per trial config in order, its :func:`rollout_metrics` on every group.

    ``jobs``: a :class:`hybrid_vb.parallel.Backend` (worker processes or Ray) or a number of
    worker processes; each (trial, group) run is one task on one torch thread. The numbers
    are the same as serially (``jobs=1``), which also runs on one torch thread (restored
    afterwards): reductions split over several threads sum in another order, and the rollouts
    then differ at 1e-8 from the workers'."""
    import torch

    from .. import parallel

    G = len(groups)
    tasks = [(t.to_dict(), gi) for t in trials for gi in range(G)]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        buf = []
        for _, m in parallel.run(_pool_task, tasks, jobs, setup=_pool_setup,
                                 setup_args=(model, groups, smooth_states), ordered=True):
            if isinstance(m, parallel.TaskFailure):
                raise HybridVBError(f"calibration candidate failed: {m.message}")
            buf.append(m)
            if len(buf) == G:
                yield buf
                buf = []
    finally:
        torch.set_num_threads(threads)


def _score_candidate(on: list[dict], off: list[dict], groups: Groups, entry: dict, label: str,
                     log) -> float:
    """:func:`worst_ratio` of one val candidate; adds it and the per-camera dx / dt to the
    candidate's report ``entry`` and logs them."""
    score = worst_ratio(on, off)
    entry["worst_ratio"] = score
    entry["per_camera"] = [{"camera": n, "dx": m["dx"], "dt": m["dt"]}
                           for (n, _), m in zip(groups, on)]
    cams = ", ".join(f"{m['dx']:.3f}/{m['dt']:.3f}" for m in on)
    log(f"  {label}: worst on/off {score:.3f} (dx/dt per camera {cams})")
    return score


def choose_correlation(model, groups: Groups, cfg: SmootherConfig, smooth_states: bool,
                       log=print, jobs: int = 1, off: list[dict] | None = None
                       ) -> tuple[float, float, dict]:
    """``rel_corr`` and ``vel_corr``: the correlations measured on the val cameras' sequences
    pooled (:func:`within_frame_correlation`, with ``cfg``), applied to no kind, velocities,
    relative positions or both, whichever gives the best :func:`worst_ratio` of the hybrid
    rollout against refine-off over the val cameras (drift off; ``off``: the refine-off
    metrics per group when already computed). Returns the two values and the report."""
    seqs = [s for _, g in groups for s in g]
    base = SmootherConfig(**{**cfg.to_dict(), "rel_corr": 0.0, "vel_corr": 0.0})
    rho = within_frame_correlation(model, seqs, base, smooth_states)
    rho = {k: float(np.clip(np.nan_to_num(v), 0.0, 1.0)) for k, v in rho.items()}
    log(f"  within-frame error correlation: rel {rho['rel']:.3f}, vel {rho['vel']:.3f}")
    off = off or refine_off_metrics(model, groups, smooth_states)
    trials = [SmootherConfig(**{**base.to_dict(), "drift_sigma": None,
                                **{f"{k}_corr": rho[k] for k in kinds}})
              for kinds in CORRELATION_KINDS]
    report = {"measured": rho, "criterion": "worst_ratio", "candidates": []}
    best = None
    for kinds, tr, on in zip(CORRELATION_KINDS, trials,
                             candidate_metrics(model, groups, trials, smooth_states, jobs)):
        entry = {"kinds": list(kinds)}
        score = _score_candidate(on, off, groups, entry,
                                 f"correlation on {'+'.join(kinds) or 'none'}", log)
        report["candidates"].append(entry)
        if best is None or score < best[0]:
            best = (score, tr)
    report["chosen"] = {"rel_corr": best[1].rel_corr, "vel_corr": best[1].vel_corr,
                        "worst_ratio": best[0]}
    return best[1].rel_corr, best[1].vel_corr, report


def choose_camera_and_feedback(model, groups: Groups, cfg: SmootherConfig,
                               sigma_data: tuple[float, float, float], smooth_states: bool,
                               log=print, jobs: int = 1, off: list[dict] | None = None
                               ) -> tuple[tuple | None, str, dict]:
    """``cam_accel_sigma`` and ``feedback``, chosen together: every camera-prior multiple of
    :data:`CAMERA_PRIOR_GRID` (multiples of the training cameras' motion-change RMS for the
    translation and the yaw, or no prior) with each feedback mode, scored by
    :func:`worst_ratio` of the hybrid rollout against refine-off over the val cameras (drift
    off: it leaves the estimate alone). The worst camera decides, not the pooled error: a
    setting that helps the default camera and hurts another is what fails on a camera the
    network never saw. ``jobs``: worker processes (:func:`candidate_metrics`); ``off``: the
    refine-off metrics per group when already computed. Returns the prior, the mode and every
    candidate's metrics."""
    off = off or refine_off_metrics(model, groups, smooth_states)
    for (name, seqs), m in zip(groups, off):
        log(f"  refine-off on {name} ({len(seqs)} val sequences): dx {m['dx']:.3f} "
            f"dt {m['dt']:.3f}")
    report = {"sigma_data": list(sigma_data), "criterion": "worst_ratio",
              "refine_off": [{"camera": n, "dx": m["dx"], "dt": m["dt"]}
                             for (n, _), m in zip(groups, off)], "candidates": []}
    cands = [(mode, mult, _camera_sigma(mult, sigma_data)) for mode in FEEDBACK_MODES
             for mult in CAMERA_PRIOR_GRID]
    trials = [SmootherConfig(**{**cfg.to_dict(), "cam_accel_sigma": sig, "feedback": mode,
                                "drift_sigma": None}) for mode, _, sig in cands]
    best = None
    for (mode, mult, sig), on in zip(cands, candidate_metrics(model, groups, trials,
                                                                smooth_states, jobs)):
        entry = {"feedback": mode, "camera_prior": None if mult is None else list(mult)}
        score = _score_candidate(on, off, groups, entry,
                                 f"feedback {mode}, camera prior x{mult}", log)
        report["candidates"].append(entry)
        if best is None or score < best[0]:
            best = (score, sig, mode)
    report["chosen"] = {"worst_ratio": best[0], "feedback": best[2]}
    return best[1], best[2], report
