"""Calibrate the smoother's noise once, on validation data, and store it in the checkpoint.

- ``pixel_sigma``: robust spread of the box centres around the projections of the true
  half-height points (heights estimated from the boxes, as the smoother does), val part.
- ``accel_sigma``: RMS of the true second differences of the training trajectories.
- ``ego_scale`` / ``rel_scale`` / ``vel_scale``: one scale per learned-prior factor kind, fitted
  on the network's predictions made inside the hybrid rollout over the val part, so that 95 %
  of their NEES fall under the chi-square 95 % quantile of their dimension; then a small grid
  on val accuracy (dx + dt) chooses between those scales and 0.35 of them, and the
  acceleration noise among 1, 4 and 20 times the data's (20: the constant-velocity prior
  barely acts). The grid and the drift fit run on the val part rendered with the default
  camera and with two other cameras (800x600 at 100 deg, 1.0 m; 1920x1080 at 70 deg, 2.0 m),
  so the noise does not fit one lens and mount height only.
- ``drift_sigma``: the std of the unobservable common velocity of camera and crowd, by which
  every world-frame covariance of frame t grows ((t sigma)^2 I): found by bisection so that the
  hybrid rollout's pedestrian positions on the val part have in95 >= 0.93 with every val
  camera (inside DESIGN.md's 0.90-0.98 band). The drift is what makes world-frame errors
  grow; nothing else sets its size.
- ``rel_corr`` / ``vel_corr``: the correlation, across the tracks of one frame, of the
  network's whitened errors of relative position and velocity, measured on the val cameras
  (:func:`within_frame_correlation`; the errors share the network's ego-motion and state
  errors, so N such priors do not hold N independent pieces of information); the smoother
  widens each prior by ``1 + corr (N - 1)``. Whether it applies to none, the velocities, the
  relative positions or both is chosen by the worst camera (below), before the camera prior.
- ``cam_accel_sigma`` and ``feedback``, chosen together: the camera constant-velocity prior
  (a multiple of the RMS change of the training observers' frame-to-frame motion, or none) and
  whether the network reads the refined state or its own rollout state at the next frame. The
  criterion is the worst camera: the largest ratio refine-on / refine-off of val ``dx`` and
  ``dt`` over the three val cameras (:func:`worst_ratio`), so a setting that helps one camera
  and hurts another loses. The drift is fitted on the worst camera too (in95 >= 0.93 on
  each).

- the one-step protocol (ground-truth t-1 state) gets its own scales and grid, from the NEES
  of the one-step predictions (``smoother_one_step`` in the checkpoint): those predictions are
  far more accurate than the rollout's, and the rollout's inflated noise would under-use them.

``--only camera`` / ``one-step`` redo one part on a calibrated checkpoint,
keeping the rest.
"""

from __future__ import annotations

import numpy as np

from . import geometry as geo
from .errors import HybridVBError
from .hybrid import TrackHeights, run_rollout
from .metrics import gt_in_first_camera
from .sequence import Sequence
from .smoother import Prediction, SmootherConfig

CHI2_95 = {1: 3.841458820694124, 2: 5.991464547107979, 3: 7.814727903251178}
MIN_PIXEL_SIGMA = 0.2  # px; ideal boxes are exact, keep the system well conditioned


def robust_std(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan")
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def pixel_residuals(seqs: list[Sequence]) -> np.ndarray:
    """Box centre minus the projection of the true half-height point (online heights); boxes
    without ground truth (a tracker's false tracks) are skipped."""
    out = []
    for seq in seqs:
        heights = TrackHeights(seq)
        for t in range(seq.T):
            for n in np.flatnonzero(seq.observed[t]):
                heights.observe(int(n), seq.boxes[t, n])
                if not np.isfinite(seq.gt_positions[t, n, 0]):
                    continue
                p = geo.transform_to(seq.gt_camera[t], seq.gt_positions[t, n])
                uv = geo.project_point(p, heights.half(int(n)), seq.camera_height,
                                       seq.intrinsics)
                out.append(geo.box_centre(seq.boxes[t, n]) - uv)
    return np.array(out).reshape(-1, 2)


def accel_sigma(seqs: list[Sequence]) -> float:
    """RMS (m per step^2, per axis) of the true second differences of every track. Not a
    robust spread: accelerations are heavy-tailed (many people stand, some turn), and a
    median-based spread would make the constant-velocity prior far too stiff."""
    d = []
    for seq in seqs:
        p = seq.gt_positions
        a = p[2:] - 2 * p[1:-1] + p[:-2]
        d.append(a[np.isfinite(a[..., 0])])
    a = np.concatenate(d) if d else np.zeros((0, 2))
    return float(np.sqrt(np.mean(a**2))) if a.size else 0.1


def _add_nees(nees: dict, cam: np.ndarray, pos: np.ndarray, t: int, out: Prediction) -> None:
    """Append the NEES of one frame's prediction ``out`` against the truth (first-camera frame
    ``cam`` (T, 3), ``pos`` (T, N, 2)) to ``nees``."""
    e = geo.pose_between(cam[t - 1], cam[t]) - out.ego
    e[2] = geo.wrap_angle(e[2])
    nees["ego"].append(_nees1(e, out.ego_cov))
    nees["ego_axes"].append(e**2 / np.diag(out.ego_cov))
    for k, truth, pred, cov, ok in _track_errors(cam, pos, t, out):
        for n in np.flatnonzero(ok):
            nees[k].append(_nees1(truth[n] - pred[n], cov[n]))


def _track_errors(cam: np.ndarray, pos: np.ndarray, t: int, out: Prediction):
    """Per learned-prior kind of the tracks, ``(kind, truth, prediction, covariance, usable)``
    for frame t: the true relative positions (in the true camera of t - 1) and velocities
    (m per step, in its axes), where the truth exists."""
    act = out.active & np.isfinite(pos[t, :, 0])
    rel = geo.transform_to(cam[t - 1], pos[t])
    vel = geo.transform_to(np.r_[0.0, 0.0, cam[t - 1, 2]], pos[t] - pos[t - 1])
    return (("rel", rel, out.pos, out.pos_cov, act),
            ("vel", vel, out.vel, out.vel_cov, act & np.isfinite(pos[t - 1, :, 0])))


def _rollout_predictions(model, seqs: list[Sequence], cfg: SmootherConfig,
                         smooth_states: bool):
    """Yield ``(cam, pos, t, Prediction)`` for every network prediction made inside the hybrid
    rollout of each sequence with ``cfg`` (truth moved into the first camera frame)."""
    for seq in seqs:
        recs = []
        run_rollout(model, seq, cfg, smooth_states,
                    on_prediction=lambda t, out, recs=recs: recs.append((t, out)))
        cam, pos = gt_in_first_camera(seq)
        for t, out in recs:
            yield cam, pos, t, out


def prediction_nees(model, seqs: list[Sequence], cfg: SmootherConfig,
                    smooth_states: bool = False) -> dict[str, np.ndarray]:
    """NEES of the network's ego-motion (3 dof), relative positions and velocities (2 dof)
    as predicted inside the hybrid rollout, against the true relative quantities."""
    nees = {"ego": [], "rel": [], "vel": [], "ego_axes": []}
    for cam, pos, t, out in _rollout_predictions(model, seqs, cfg, smooth_states):
        _add_nees(nees, cam, pos, t, out)
    return {k: np.array(v) for k, v in nees.items()}  # ego_axes: (M, 3)


def one_step_prediction_nees(model, seqs: list[Sequence], smooth_states: bool = False
                             ) -> dict[str, np.ndarray]:
    """As :func:`prediction_nees`, for the one-step protocol's predictions (ground-truth t-1
    state): these are far more accurate than the rollout's, so they get their own scales."""
    from .model.rollout import one_step_predictions

    nees = {"ego": [], "rel": [], "vel": [], "ego_axes": []}
    for seq, p in zip(seqs, one_step_predictions(model, seqs, smooth_states)):
        cam, pos = gt_in_first_camera(seq)
        for t in range(1, seq.T):
            _add_nees(nees, cam, pos, t, Prediction(
                ego=p["ego"][t], ego_cov=p["ego_cov"][t], pos=p["pos"][t],
                pos_cov=p["pos_cov"][t], vel=p["vel"][t], vel_cov=p["vel_cov"][t],
                active=p["active"][t]))
    return {k: np.array(v) for k, v in nees.items()}


def within_frame_correlation(model, seqs: list[Sequence], cfg: SmootherConfig,
                             smooth_states: bool = False) -> dict[str, float]:
    """Pairwise correlation, across the tracks of one frame, of the network's whitened errors
    of relative position and velocity (predicted inside the hybrid rollout with ``cfg``,
    against the truth as in :func:`prediction_nees`).

    With ``z_i = L_i^-1 e_i`` per track (``L_i`` the Cholesky factor of its covariance), pooled
    over frames with at least two tracks: ``rho = sum (|sum_i z_i|^2 - sum_i |z_i|^2) /
    sum (N - 1) sum_i |z_i|^2`` (equicorrelated errors of any common scale give ``rho``).
    Returns ``{"rel": rho, "vel": rho}`` (NaN where no frame had two tracks)."""
    acc = {"rel": [0.0, 0.0], "vel": [0.0, 0.0]}
    for cam, pos, t, out in _rollout_predictions(model, seqs, cfg, smooth_states):
        for k, truth, pred, cov, ok in _track_errors(cam, pos, t, out):
            idx = np.flatnonzero(ok)
            if idx.size >= 2:
                _add_correlation(acc[k], truth[idx] - pred[idx], cov[idx])
    return {k: (a / b if b > 0 else float("nan")) for k, (a, b) in acc.items()}


def _add_correlation(acc: list, err: np.ndarray, cov: np.ndarray) -> None:
    """Add one frame's errors ``err (N, 2)`` with covariances ``cov (N, 2, 2)`` to the sums of
    :func:`within_frame_correlation`."""
    z = np.linalg.solve(np.linalg.cholesky(cov), err[..., None])[..., 0]
    s = z.sum(0)
    own = float((z * z).sum())
    acc[0] += float(s @ s) - own
    acc[1] += (len(z) - 1) * own


# which learned-prior kinds get the measured within-frame correlation (chosen on val)
CORRELATION_KINDS = ((), ("vel",), ("rel",), ("rel", "vel"))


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


def scales_from_nees(cfg: SmootherConfig, nees: dict[str, np.ndarray]) -> None:
    """Set ``cfg``'s learned-prior scales so that 95 % of each kind's NEES fall under the
    chi-square 95 % quantile of its dimension (the ego-motion per axis)."""
    for k, attr, dim in (("rel", "rel_scale", 2), ("vel", "vel_scale", 2)):
        if nees[k].size:  # the NEES were measured with the network's own covariances
            setattr(cfg, attr, max(float(np.quantile(nees[k], 0.95)) / CHI2_95[dim], 1e-3))
    if nees["ego_axes"].size:  # the ego-motion per axis: its errors differ most by axis
        q = np.quantile(nees["ego_axes"].reshape(-1, 3), 0.95, axis=0) / CHI2_95[1]
        cfg.ego_scale = tuple(float(max(x, 1e-3)) for x in q)


def calibrate_one_step(model, seqs: list[Sequence], cfg: SmootherConfig, accel_data: float,
                       smooth_states: bool = False, log=print) -> tuple[SmootherConfig, dict]:
    """The smoother's config for the one-step protocol: ``cfg``'s pixel noise, scales from
    the one-step predictions' NEES, then the same grid (scales x {0.35, 1}, acceleration noise
    ``accel_data`` (m, the trajectories' RMS) x {1, 4, 20}, the camera prior of ``cfg`` on or
    off) on val one-step refine-on
    ``dx + dt``, then the covariance scale (:func:`fit_cov_scale`); no drift (t-1 is ground
    truth)."""
    from .hybrid import run_one_step
    from .metrics import error_terms, summarize

    # no drift (t - 1 is ground truth) and no within-frame correlation: it was measured on
    # the rollout's predictions, whose errors share the network's own state errors
    base = SmootherConfig(**{**cfg.to_dict(), "drift_sigma": None, "rel_corr": 0.0,
                             "vel_corr": 0.0})
    scales_from_nees(base, one_step_prediction_nees(model, seqs, smooth_states))
    ego = "/".join(f"{x:.2f}" for x in np.broadcast_to(base.ego_scale, (3,)))
    log(f"one-step: NEES scales ego {ego} rel {base.rel_scale:.2f} vel {base.vel_scale:.2f}")
    report, best = {"grid": []}, None
    grid = [(m, a, c) for c in dict.fromkeys((None, base.cam_accel_sigma))
            for m in GRID_SCALE for a in GRID_ACCEL]
    for mult, am, cam in grid:
        trial = SmootherConfig(**{**base.to_dict(), "accel_sigma": accel_data * am,
                                  "cam_accel_sigma": cam,
                                  **{a: _mul(getattr(base, a), mult)
                                     for a in ("ego_scale", "rel_scale", "vel_scale")}})
        terms = []
        for seq in seqs:
            run = run_one_step(model, seq, trial, smooth_states)
            terms.append(error_terms(seq, run.camera, run.positions, "one-step",
                                     run.positions_cov))
        m = summarize(terms)
        report["grid"].append({"scale_mult": mult, "accel_mult": am,
                               "camera_prior": cam is not None, "dx": m["dx"],
                               "dt": m["dt"], "in95": m["in95"]})
        log(f"  one-step scales x{mult}, accel x{am}, camera prior "
            f"{'on' if cam else 'off'}: val dx {m['dx']:.3f} dt {m['dt']:.3f} "
            f"in95 {m['in95']:.3f}")
        if best is None or m["dx"] + m["dt"] < best[0]:
            best = (m["dx"] + m["dt"], trial)
    cfg1 = best[1]
    cfg1.cov_scale, report["cov_scale"] = fit_cov_scale(model, seqs, cfg1, smooth_states,
                                                        log=log)
    return cfg1, report


def fit_cov_scale(model, seqs: list[Sequence], cfg: SmootherConfig, smooth_states: bool,
                  target: float = 0.93, log=print) -> tuple[float, dict]:
    """The factor on the one-step refined covariances that gives val in95 = ``target``. The
    network reads the same boxes as the reprojection factors, so its errors and theirs are
    not independent and the fused covariance is too small; one scale, fitted like the
    rollout's drift, makes it honest (it leaves the estimate alone)."""
    from .hybrid import run_one_step

    trial = SmootherConfig(**{**cfg.to_dict(), "cov_scale": 1.0})
    E, C = [], []
    for seq in seqs:
        run = run_one_step(model, seq, trial, smooth_states)
        _, pos = gt_in_first_camera(seq)
        ok = seq.observed & np.isfinite(run.positions[..., 0]) \
            & np.isfinite(run.positions_cov[..., 0, 0]) & np.isfinite(pos[..., 0])
        ok[0] = False  # frame 0: back-projection, not the smoother
        E.append((run.positions - pos)[ok])
        C.append(run.positions_cov[ok])
    E, C = np.concatenate(E), np.concatenate(C)
    nees = np.einsum("ni,nij,nj->n", E, np.linalg.inv(C), E)
    # in95(s) = share of nees / s <= chi2: s = the target quantile of nees over chi2
    scale = max(1.0, float(np.quantile(nees, target)) / CHI2_95[2])
    rep = {"in95_without": float(np.mean(nees <= CHI2_95[2])),
           "in95_with": float(np.mean(nees / scale <= CHI2_95[2])), "n": int(E.shape[0])}
    log(f"one-step covariance scale {scale:.2f}: val in95 {rep['in95_without']:.3f} -> "
        f"{rep['in95_with']:.3f} ({rep['n']} observed positions)")
    return scale, rep


def rollout_metrics(model, seqs: list[Sequence], cfg: SmootherConfig,
                    smooth_states: bool = False) -> dict[str, float]:
    """Pooled metrics (:func:`hybrid_vb.metrics.summarize`) of the hybrid rollout over
    ``seqs`` with ``cfg``: what every val choice of the calibration compares."""
    from .metrics import error_terms, summarize

    terms = []
    for seq in seqs:
        run = run_rollout(model, seq, cfg, smooth_states)
        terms.append(error_terms(seq, run.camera, run.positions, "rollout"))
    return summarize(terms)


def _nees1(e, C) -> float:
    return float(e @ np.linalg.solve(C, e))


def calibrate(model, val_seqs: list[Sequence], train_seqs: list[Sequence],
              base: SmootherConfig | None = None, smooth_states: bool = False,
              passes: int = 1, log=print, groups: Groups | None = None, jobs: int = 1
              ) -> tuple[SmootherConfig, dict]:
    """Fit the smoother's noise on validation data (``groups``: the val part per camera,
    default ``val_seqs`` alone, for the grid, the camera prior, the feedback and the drift).
    Returns the config and a report."""
    groups = groups or [("default", val_seqs)]
    grid_seqs = [s for _, seqs in groups for s in seqs]

    cfg = SmootherConfig(**(base.to_dict() if base else {}))
    r = pixel_residuals(val_seqs)
    cfg.pixel_sigma = max(MIN_PIXEL_SIGMA, robust_std(r))
    accel = accel_sigma(train_seqs)
    cfg.accel_sigma = accel
    cfg.drift_sigma, cfg.drift_mode = None, "covariance"
    report = {"pixel_sigma": cfg.pixel_sigma, "accel_sigma_data": accel, "passes": [],
              "grid": []}
    attrs = {"ego": "ego_scale", "rel": "rel_scale", "vel": "vel_scale"}
    for _ in range(passes):
        scales_from_nees(cfg, prediction_nees(model, val_seqs, cfg, smooth_states))
        report["passes"].append({k: getattr(cfg, a) for k, a in attrs.items()})
        ego = "/".join(f"{x:.2f}" for x in np.broadcast_to(cfg.ego_scale, (3,)))
        log(f"calibration: pixel {cfg.pixel_sigma:.3f} px, accel {accel:.3f} m, NEES scales "
            f"ego {ego} rel {cfg.rel_scale:.2f} vel {cfg.vel_scale:.2f}")
    # the 95 % quantile guards the tails; a grid on val accuracy picks how much of it to keep,
    # and how stiff the constant-velocity prior is (true tracks are smoother than estimates)
    best = None
    for mult in GRID_SCALE:
        for am in GRID_ACCEL:
            trial = SmootherConfig(**{**cfg.to_dict(), "accel_sigma": accel * am,
                                      **{a: _mul(getattr(cfg, a), mult) for a in attrs.values()}})
            m = rollout_metrics(model, grid_seqs, trial, smooth_states)
            score = m["dx"] + m["dt"]
            report["grid"].append({"scale_mult": mult, "accel_mult": am, "dx": m["dx"],
                                   "dt": m["dt"]})
            log(f"  scales x{mult}, accel x{am}: val dx {m['dx']:.3f} dt {m['dt']:.3f}")
            if best is None or score < best[0]:
                best = (score, trial)
    cfg = best[1]
    off = refine_off_metrics(model, groups, smooth_states)
    cfg.rel_corr, cfg.vel_corr, report["correlation"] = choose_correlation(
        model, groups, cfg, smooth_states, log=log, jobs=jobs, off=off)
    cfg.cam_accel_sigma, cfg.feedback, report["camera_prior"] = choose_camera_and_feedback(
        model, groups, cfg, camera_accel_sigma(train_seqs), smooth_states, log=log, jobs=jobs,
        off=off)
    cfg.drift_sigma, report["drift"] = fit_drift(model, groups, cfg, smooth_states, log=log)
    return cfg, report


# (translation, yaw) multiples of the data's RMS; a yaw multiple of None leaves the yaw free
# (sigma YAW_FREE); None alone: no camera prior
CAMERA_PRIOR_GRID = (None,) + tuple((mt, my) for mt in (0.35, 0.5, 1.0)
                                    for my in (0.35, 1.0, None))
YAW_FREE = 10.0  # rad per step: a yaw change the prior does not resist
FEEDBACK_MODES = ("refined", "network")

Groups = list[tuple[str, list[Sequence]]]


def refine_off_metrics(model, groups: Groups, smooth_states: bool = False) -> list[dict]:
    """Per group, the pooled metrics of the network's own rollout (refine-off)."""
    from .metrics import error_terms, summarize
    from .model.rollout import rollout_sequences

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

    from . import parallel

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


def _mul(scale, m: float):
    return tuple(float(x) * m for x in scale) if isinstance(scale, (tuple, list)) else scale * m


GRID_SCALE = (0.35, 1.0)
GRID_ACCEL = (1.0, 4.0, 20.0)
# the val part is rendered with the default camera and, for the grid and the drift fit, also
# with two others (never the held-out check's), so the noise suits more than one camera
CALIBRATION_CAMERAS = ((800, 600, 100.0, 1.0), (1920, 1080, 70.0, 2.0))
ONE_STEP_PER_CAMERA = 40


def camera_accel_sigma(seqs: list[Sequence]) -> tuple[float, float, float]:
    """RMS per axis (forward m, left m, yaw rad, per step) of the step-to-step change of the
    true camera motion, ``Local(between(T0, T1), between(T1, T2))``, over ``seqs``."""
    import gtsam

    e = []
    for seq in seqs:
        cam, _ = gt_in_first_camera(seq)
        P = [gtsam.Pose2(*c) for c in cam]
        for t in range(2, len(P)):
            e.append(np.asarray(P[t - 2].between(P[t - 1]).localCoordinates(
                P[t - 1].between(P[t]))).reshape(3))
    if not e:
        raise ValueError("no sequence of three frames to measure the camera's motion on")
    return tuple(float(max(x, 1e-4)) for x in np.sqrt(np.mean(np.square(e), axis=0)))


def drift_residuals(model, seqs: list[Sequence], cfg: SmootherConfig,
                    smooth_states: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Errors (M, 2), smoother covariances without drift (M, 2, 2) and frame indices (M,) of
    every observed position of a hybrid rollout over ``seqs``."""
    base = SmootherConfig(**{**cfg.to_dict(), "drift_sigma": None})
    E, C, F = [], [], []
    for seq in seqs:
        r = run_rollout(model, seq, base, smooth_states)
        _, pos = gt_in_first_camera(seq)
        ok = seq.observed & np.isfinite(r.positions[..., 0]) & np.isfinite(pos[..., 0])
        E.append((r.positions - pos)[ok])
        C.append(r.positions_cov[ok])
        F.append(np.nonzero(ok)[0])
    return np.concatenate(E), np.concatenate(C), np.concatenate(F).astype(np.float64)


def in95_with_drift(E, C, F, sigma: float) -> float:
    """Share of NEES <= chi2_95(2) when each covariance grows by ``(t sigma)^2 I``."""
    cov = C + ((F * sigma) ** 2)[:, None, None] * np.eye(2)
    nees = np.einsum("ni,nij,nj->n", E, np.linalg.inv(cov), E)
    return float(np.mean(nees <= CHI2_95[2]))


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


def drift_for_groups(residuals: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                     target: float = 0.93, bounds=(1e-4, 1.0)) -> float | None:
    """The smallest ``drift_sigma`` giving in95 >= ``target`` on every group of residuals
    ``(E, C, F)`` (:func:`drift_residuals`): the largest of the per-group bisections, or None
    where every group reaches the target without drift."""
    sig = [_bisect_drift(E, C, F, target, bounds) for E, C, F in residuals if E.shape[0]]
    sig = [x for x in sig if x is not None]
    return max(sig) if sig else None


def fit_drift(model, groups: Groups, cfg: SmootherConfig, smooth_states: bool,
              target: float = 0.93, bounds=(1e-4, 1.0), log=print):
    """``drift_sigma`` (m per step) for val in95 >= ``target`` on every val camera (the worst
    camera decides, as in :func:`choose_camera_and_feedback`). The drift leaves the estimate
    alone (``drift_mode="covariance"``), so one hybrid run per camera gives the residuals and
    the bisection runs on them alone."""
    res = [drift_residuals(model, seqs, cfg, smooth_states) for _, seqs in groups]
    sigma = drift_for_groups(res, target, bounds)
    rep = {"target": target, "per_camera": []}
    for (name, _), (E, C, F) in zip(groups, res):
        rep["per_camera"].append({"camera": name, "n": int(E.shape[0]),
                                  "in95_without": in95_with_drift(E, C, F, 0.0),
                                  "in95_with": in95_with_drift(E, C, F, sigma or 0.0)})
        log(f"  drift on {name}: val in95 {rep['per_camera'][-1]['in95_without']:.3f} -> "
            f"{rep['per_camera'][-1]['in95_with']:.3f} ({E.shape[0]} observed positions)")
    log(f"drift {sigma if sigma is None else round(sigma, 4)} m/step (worst camera in95 "
        f">= {target})")
    return sigma, rep


def calibrate_checkpoint(path, max_sequences: int | None = None, log=print,
                         only: str | None = None, jobs: int = 1) -> dict:
    """Calibrate a ViewBirdiformer checkpoint on its own val part and store the result in it
    (``only="camera"``: keep its scales, re-choose the within-frame correlation, then the
    camera prior and the feedback mode together, and re-fit the drift; ``only="one-step"``:
    keep the rollout calibration, redo the one-step protocol's). ``max_sequences`` per val
    camera (None or 0: all); ``jobs``: worker processes for the val-accuracy candidates."""
    from .data.render import CameraConfig, RenderConfig
    from .model.checkpoint import load_checkpoint, save_checkpoint
    from .train import split_sequences

    model, tcfg, calib, meta = load_checkpoint(path)
    if not getattr(model, "predicts_camera", True):
        raise ValueError("only ViewBirdiformer checkpoints drive the smoother")

    def subset(seqs, k):
        return seqs[::max(1, len(seqs) // k)][:k] if k else seqs

    val = subset(split_sequences(tcfg.scene, tcfg.split, "val", tcfg.condition), max_sequences)
    # every camera gets as many sequences: the worst camera decides, so each camera's
    # figures need the same precision
    k_other = max_sequences or None
    groups = [("default camera", val)]
    for w, h, fov, ch in CALIBRATION_CAMERAS:
        rc = RenderConfig(camera=CameraConfig(w, h, fov, ch), condition=tcfg.condition)
        groups.append((f"{w}x{h} {fov:g} deg {ch:g} m",
                       subset(split_sequences(tcfg.scene, tcfg.split, "val", tcfg.condition,
                                              render=rc), k_other)))
    # the one-step part's grid runs on at most ONE_STEP_PER_CAMERA sequences per camera
    val_cams = [s for _, seqs in groups
                for s in subset(seqs, min(max_sequences or ONE_STEP_PER_CAMERA,
                                          ONE_STEP_PER_CAMERA))]
    if only is not None:
        if "smoother" not in calib:
            raise ValueError(f"{path}: no calibration to keep; calibrate it fully first")
        cfg = SmootherConfig.from_dict(calib["smoother"])
        report = dict(calib.get("report", {}))
    if only == "camera":
        old_prior = cfg.cam_accel_sigma
        train = split_sequences(tcfg.scene, tcfg.split, "train", tcfg.condition)
        off = refine_off_metrics(model, groups, tcfg.smooth_states)
        cfg.rel_corr, cfg.vel_corr, report["correlation"] = choose_correlation(
            model, groups, cfg, tcfg.smooth_states, log=log, jobs=jobs, off=off)
        cfg.cam_accel_sigma, cfg.feedback, report["camera_prior"] = \
            choose_camera_and_feedback(model, groups, cfg, camera_accel_sigma(train),
                                       tcfg.smooth_states, log=log, jobs=jobs, off=off)
        report.pop("feedback", None)
        report["selection_sequences"] = [len(seqs) for _, seqs in groups]
        cfg.drift_sigma, report["drift"] = fit_drift(model, groups, cfg, tcfg.smooth_states,
                                                     log=log)
    elif only is None:
        calib = {}
        train = split_sequences(tcfg.scene, tcfg.split, "train", tcfg.condition)
        cfg, report = calibrate(model, val, train, smooth_states=tcfg.smooth_states, log=log,
                                groups=groups, jobs=jobs)
    # the one-step part reads the camera prior only (as one of its grid's candidates)
    if only in (None, "one-step") or (only == "camera" and cfg.cam_accel_sigma != old_prior):
        accel = report.get("accel_sigma_data") if only else None
        if accel is None:
            accel = accel_sigma(split_sequences(tcfg.scene, tcfg.split, "train",
                                                tcfg.condition))
        cfg1, report["one_step"] = calibrate_one_step(model, val_cams, cfg, accel,
                                                      tcfg.smooth_states, log=log)
        calib["smoother_one_step"] = cfg1.to_dict()
    calib = {**calib, "smoother": cfg.to_dict(), "report": report,
             "fitted_on": f"{tcfg.scene}/{tcfg.split}/val/{tcfg.condition}",
             "val_sequences": len(val)}
    save_checkpoint(path, model, tcfg, calibration=calib, meta=meta)
    return calib


def main(argv=None) -> int:
    import argparse
    import sys
    from pathlib import Path

    from . import parallel
    from .errors import HybridVBError

    p = argparse.ArgumentParser(prog="python -m hybrid_vb.calibration",
                                description="Fit the smoother's noise on a checkpoint's val part "
                                "(pixel and acceleration noise, learned-prior scales) and store "
                                "it in the checkpoint.")
    p.add_argument("checkpoints", nargs="+", type=Path)
    p.add_argument("--max-sequences", type=int, default=40,
                   help="val sequences used per camera (evenly spaced), to bound the time; "
                   "0: all of them")
    parallel.add_arguments(p, "val-accuracy candidates (correlation, camera prior / "
                           "feedback; one task per candidate and val camera)")
    p.add_argument("--only", choices=("camera", "one-step"), default=None,
                   help="keep the stored rollout calibration and redo one part: camera "
                   "(re-choose the within-frame error correlation, then the camera "
                   "constant-velocity prior and the feedback mode "
                   "together, re-fit the drift and the one-step part) or one-step (the "
                   "one-step protocol's own scales)")
    a = p.parse_args(argv)
    try:
        backend = parallel.from_args(a)
        for ck in a.checkpoints:
            calibrate_checkpoint(ck, a.max_sequences, log=lambda m, ck=ck: print(f"{ck}: {m}"),
                                 only=a.only, jobs=backend)
    except (HybridVBError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
