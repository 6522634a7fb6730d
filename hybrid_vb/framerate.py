"""The frame-rate rule of FORMAT.md: ``dt`` is honoured.

The network was trained on ETH/UCY's 0.4 s steps (:data:`NETWORK_DT`). A sequence at another rate
is resampled to that step: for every step time ``k * 0.4 s`` the input frame nearest to it is a
*keyframe*, and only keyframes are estimated. The result then gets one row per **input** frame
(:func:`expand_result`): poses interpolated on SE(2) between the keyframes around a row,
positions and covariances linearly (a track is interpolated where both keyframes estimate it;
rows after the last keyframe are extrapolated at the last step's velocity, with the last
keyframe's covariance), and ``keyframe`` (T,) marks the estimated rows.

A rate is served when every step time has an input frame within :data:`TIME_TOLERANCE` of a step
(0.02 s) — any rate of 25 Hz and above, every multiple of 2.5 Hz (2.5 Hz itself, 5, 7.5, 10,
12.5, 15, 20 Hz: frames on every step), and a few others whose frames come close enough (24 Hz:
within 0.017 s). Otherwise :func:`plan_keyframes` refuses in one line: frames further apart than
one step (``dt`` > 0.42 s) cannot be served, nor rates whose frames fall between the steps
(0.3 s, 0.39 s, 7 Hz, and 23.976 Hz video over more than a few seconds: 0.021 s off); where a
served rate is within :data:`NEAR_RATE` of the file's (23.976 -> 24 Hz), the refusal names it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import geometry as geo
from .errors import ConfigError
from .sequence import Result, Sequence

NETWORK_DT = 0.4  # s, the step of every training sequence (ETH/UCY annotations)
TIME_TOLERANCE = 0.05  # share of a step a keyframe may lie off its step time (0.02 s)
NEAR_RATE = 0.005  # a served rate this close (relative) to a refused one is named in the refusal


@dataclass(frozen=True)
class Keyframes:
    """Which input frames are estimated.

    ``index (K,)`` int: input frame of each network step (strictly increasing, starts at 0);
    ``input_T``: input frames; ``input_dt``, ``step``: seconds per input frame / network step.
    """

    index: np.ndarray
    input_T: int
    input_dt: float
    step: float

    @property
    def identity(self) -> bool:
        return self.index.size == self.input_T

    @property
    def mask(self) -> np.ndarray:
        """(input_T,) bool: the rows that were estimated."""
        m = np.zeros(self.input_T, dtype=bool)
        m[self.index] = True
        return m


def plan_keyframes(dt: float, T: int, step: float = NETWORK_DT, where: str = "sequence",
                   tolerance: float = TIME_TOLERANCE) -> Keyframes:
    """Keyframes of a sequence of ``T`` frames ``dt`` seconds apart for a network of ``step``
    seconds; raises :class:`ConfigError` (one line naming ``where`` and ``dt``) where the rate
    cannot be served."""
    tol = tolerance * step
    if abs(dt - step) <= 1e-9 * step:
        return Keyframes(np.arange(T), T, float(dt), float(step))
    advice = (f"the network steps {step:g} s; give frames {step:g} s apart, or at 25 Hz or "
              f"more (any rate whose frames lie within {tol:g} s of every {step:g} s step)")
    if dt > step + tol:
        raise ConfigError(f"{where}: key 'dt': frames {dt:g} s apart are further apart than one "
                          f"network step; {advice}")
    span = (T - 1) * dt
    n_steps = int(np.floor(span / step + tolerance)) + 1
    if n_steps < 2:
        raise ConfigError(f"{where}: key 'dt': {T} frames of {dt:g} s span {span:g} s, less "
                          f"than one network step ({step:g} s)")
    target = np.arange(n_steps) * step
    index = np.clip(np.rint(target / dt).astype(np.int64), 0, T - 1)
    off = np.abs(index * dt - target)
    if (off > tol).any() or (np.diff(index) <= 0).any():
        k = int(np.argmax(off))
        raise ConfigError(f"{where}: key 'dt': frames {dt:g} s apart miss the network's steps "
                          f"(step {k} at {target[k]:g} s: the nearest frame is {off[k]:.3g} s "
                          f"off); {advice}{_near_rate(dt, T, step, tolerance)}")
    return Keyframes(index, T, float(dt), float(step))


def _near_rate(dt: float, T: int, step: float, tolerance: float) -> str:
    """The refusal's last words where a served rate lies within :data:`NEAR_RATE` of ``1 /
    dt`` (NTSC's 23.976 Hz and 24 Hz): reading the frames at it only scales time."""
    rate = 1.0 / dt
    candidates = [2.5 * k for k in range(1, 10)] + [24.0, 25.0]
    for near in sorted(candidates, key=lambda r: abs(r - rate)):
        if abs(near / rate - 1) > NEAR_RATE:
            break
        try:
            plan_keyframes(1.0 / near, T, step, tolerance=tolerance)
        except ConfigError:
            continue
        return (f". {near:g} Hz is served and {100 * abs(near / rate - 1):.1f} % off: read at "
                f"it (import-mot --fps {near:g}, or dt {1 / near:g}), the video's clock runs "
                f"{100 * abs(near / rate - 1):.1f} % {'fast' if near > rate else 'slow'}, and "
                "so do the speeds")
    return ""


def keyframe_sequence(seq: Sequence, kf: Keyframes) -> Sequence:
    """The keyframes of ``seq`` as a sequence at the network's step (boxes, ground truth and
    frame ids of those frames; tracks never seen on a keyframe keep their all-NaN column, so
    the track order stays the input's). Of the extra keys only ``bottom_cut`` is carried (of
    those frames), the one the estimator reads."""
    if kf.identity:
        return seq
    pick = kf.index
    extras = {} if "bottom_cut" not in seq.extras else {
        "bottom_cut": np.asarray(seq.extras["bottom_cut"], dtype=bool)[pick]}
    return replace(
        seq, dt=kf.step, boxes=seq.boxes[pick],
        gt_camera=None if seq.gt_camera is None else seq.gt_camera[pick],
        gt_positions=None if seq.gt_positions is None else seq.gt_positions[pick],
        frame_ids=None if seq.frame_ids is None else seq.frame_ids[pick], extras=extras,
        odometry=None if seq.odometry is None else compose_odometry(seq.odometry, pick),
        odometry_sigma=None if seq.odometry_sigma is None else
        seq.odometry_sigma * np.sqrt(np.diff(pick).mean()))


def compose_odometry(odometry: np.ndarray, pick: np.ndarray) -> np.ndarray:
    """Per-frame readings (T-1, 3) -> readings between the frames ``pick`` (K,) (K-1, 3): the
    readings of each span composed on SE(2) (yaw increments summed where only the yaw is
    read); NaN where any reading of the span is missing. The stated sigma grows with the
    square root of the span (:func:`keyframe_sequence`), per axis of the span's first camera:
    an approximation that leaves out how the span's turns mix the steps' ``dx, dy`` axes
    (nothing where ``sigma_x == sigma_y``) and the yaw noise's part in the translation."""
    out = np.full((pick.size - 1, 3), np.nan)
    for j, (a, b) in enumerate(zip(pick[:-1], pick[1:])):
        span = odometry[a:b]
        if np.isfinite(span).all():
            acc = np.zeros(3)
            for r in span:
                acc = geo.pose_compose(acc, r)
            out[j] = acc
        elif np.isfinite(span[:, 2]).all():
            out[j, 2] = geo.wrap_angle(span[:, 2].sum())
    return out


def _brackets(kf: Keyframes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per input row: the keyframe slots ``(a, b)`` it lies between and its share ``s`` from
    ``a`` to ``b`` (``s`` > 1 past the last keyframe, where ``a, b`` are the last two)."""
    rows = np.arange(kf.input_T)
    K = kf.index.size
    b = np.clip(np.searchsorted(kf.index, rows, side="right"), 1, K - 1)
    a = b - 1
    s = (rows - kf.index[a]) / (kf.index[b] - kf.index[a])
    return a, b, s


def _lerp(v: np.ndarray, a, b, s) -> np.ndarray:
    """Linear in ``s`` between rows ``a`` and ``b`` of ``v``; NaN where either is NaN, except
    past the last keyframe (``s`` > 1), where a NaN earlier row holds the last value."""
    sh = s.reshape((-1,) + (1,) * (v.ndim - 1))
    out = (1.0 - sh) * v[a] + sh * v[b]
    past = s >= 1.0
    if past.any():
        hold = v[b[past]]
        out[past] = np.where(np.isfinite(out[past]), out[past], hold)
    return out


def expand_result(res: Result, kf: Keyframes) -> Result:
    """A result over the keyframes -> one row per input frame (module docstring), with
    ``keyframe (T,) bool``, ``input_dt`` and ``network_dt`` added. Identity when every frame
    is a keyframe (``keyframe`` all true)."""
    extras = dict(res.extras)
    extras["keyframe"] = kf.mask
    extras["input_dt"] = np.array(kf.input_dt)
    extras["network_dt"] = np.array(kf.step)
    if kf.identity:
        return replace(res, extras=extras)
    a, b, s = _brackets(kf)
    K = kf.index.size
    at_key = np.full(kf.input_T, -1)
    at_key[kf.index] = np.arange(K)

    def expand(key: str, v: np.ndarray) -> np.ndarray:
        v = np.asarray(v)
        if v.ndim == 0 or v.shape[0] != K:
            return v
        if v.dtype == bool:  # e.g. refine_failed: either keyframe around the row
            out = v[a] | v[b]
        elif key.startswith("timing_"):  # time spent: on the keyframes only
            out = np.zeros((kf.input_T,) + v.shape[1:], dtype=v.dtype)
        elif v.dtype.kind != "f":
            out = v[np.where(at_key >= 0, at_key, a)]
        elif key.endswith("camera") and v.shape[1:] == (3,):
            out = geo.pose_interpolate(v[a], v[b], s)
        elif key.endswith(("_cov", "drift_variance", "unseen_variance")):
            out = _lerp(v, a, b, np.minimum(s, 1.0))  # past the last keyframe: held
        else:
            out = _lerp(v, a, b, s)
        keys = at_key >= 0
        out[keys] = v[at_key[keys]]  # estimated rows exactly as estimated
        return out

    main = {k: expand(k, getattr(res, k)) for k in
            ("camera", "positions", "camera_cov", "positions_cov", "raw_camera",
             "raw_positions")}
    for k, v in list(extras.items()):
        if k not in ("keyframe",):
            extras[k] = expand(k, v)
    return replace(res, extras=extras, **main)
