"""Noise measured on data: the pixel residuals and their robust spread, the acceleration RMS of
the training tracks and of the training cameras' motion, the NEES of the network's predictions
(inside the hybrid rollout and in the one-step protocol), the learned-prior scales they give,
and the within-frame correlation of the network's errors."""

from __future__ import annotations

import numpy as np

from .. import geometry as geo
from ..hybrid import TrackHeights, run_rollout
from ..metrics import gt_in_first_camera
from ..sequence import Sequence
from ..smoother import Prediction, SmootherConfig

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


def _nees1(e, C) -> float:
    return float(e @ np.linalg.solve(C, e))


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
    from ..model.rollout import one_step_predictions

    nees = {"ego": [], "rel": [], "vel": [], "ego_axes": []}
    for seq, p in zip(seqs, one_step_predictions(model, seqs, smooth_states)):
        cam, pos = gt_in_first_camera(seq)
        for t in range(1, seq.T):
            _add_nees(nees, cam, pos, t, Prediction(
                ego=p["ego"][t], ego_cov=p["ego_cov"][t], pos=p["pos"][t],
                pos_cov=p["pos_cov"][t], vel=p["vel"][t], vel_cov=p["vel_cov"][t],
                active=p["active"][t]))
    return {k: np.array(v) for k, v in nees.items()}


def scales_from_nees(cfg: SmootherConfig, nees: dict[str, np.ndarray]) -> None:
    """Set ``cfg``'s learned-prior scales so that 95 % of each kind's NEES fall under the
    chi-square 95 % quantile of its dimension (the ego-motion per axis)."""
    for k, attr, dim in (("rel", "rel_scale", 2), ("vel", "vel_scale", 2)):
        if nees[k].size:  # the NEES were measured with the network's own covariances
            setattr(cfg, attr, max(float(np.quantile(nees[k], 0.95)) / CHI2_95[dim], 1e-3))
    if nees["ego_axes"].size:  # the ego-motion per axis: its errors differ most by axis
        q = np.quantile(nees["ego_axes"].reshape(-1, 3), 0.95, axis=0) / CHI2_95[1]
        cfg.ego_scale = tuple(float(max(x, 1e-3)) for x in q)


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
