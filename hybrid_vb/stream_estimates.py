"""The estimate a stream returns for a frame (:class:`FrameEstimate`): from the online core's
record of a keyframe (:func:`keyframe_estimate`), or the last keyframes' propagated to a frame
between them (:func:`propagated`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import geometry as geo
from .records import FrameRecord, is_spd, sym


@dataclass(frozen=True)
class FrameEstimate:
    """The estimate for one frame, in the first camera's frame (FORMAT.md, as ``result.npz``).

    ``camera`` (3,) ``[x, y, yaw]`` (m, m, rad) with ``camera_cov`` (3, 3) in world axes;
    ``positions``: track id -> (2,) ground position (m) of each track seen at the keyframe or
    still in the estimator's state (seen within the last few steps), with ``positions_cov``
    (id -> (2, 2), symmetric positive definite); ``refine_failed``: the smoother failed on the
    keyframe and the network's estimate stands in (FORMAT.md, failures on one frame).

    ``keyframe``: this frame was estimated (one of the network's 0.4 s steps); otherwise the
    estimate is the last keyframe's propagated to ``timestamp`` at the last step's velocity
    (camera on SE(2), positions linearly; covariances held; a track seen only at the last
    keyframe held). ``step``: the network step the estimate comes from; ``offset`` (s): how far
    that keyframe lay from its step's due time; ``dropped``: ids whose boxes on this frame
    were dropped as unusable (FORMAT.md, unusable boxes: absurd, wholly outside the image, or
    not below the horizon). ``drift_variance`` (m^2): the common drift term inside every
    position covariance of this frame (camera x, y and each track, times I; 0 refine-off):
    ``positions_cov[i] - drift_variance * I`` is the graph's own marginal of track i;
    ``yaw_drift_variance`` (rad^2) the same for the camera's yaw variance ``camera_cov[2, 2]``.
    ``relative``: id -> (2,) each track's position relative to this frame's camera (its ground
    frame, x forward, y left: where a robot sees it), with ``relative_cov`` (id -> (2, 2)) from
    the window's joint marginal of camera and track (the drift term does not enter it; empty
    where the frame was not refined: refine off, a fallback)."""

    camera: np.ndarray
    camera_cov: np.ndarray
    positions: dict
    positions_cov: dict
    refine_failed: bool
    keyframe: bool
    timestamp: float
    step: int
    offset: float = 0.0
    dropped: tuple = field(default_factory=tuple)
    drift_variance: float = 0.0
    # the yaw drift term (rad^2) inside ``camera_cov[2, 2]`` (records.yaw_drift_variance)
    yaw_drift_variance: float = 0.0
    relative: dict = field(default_factory=dict)
    relative_cov: dict = field(default_factory=dict)


def keyframe_estimate(rec: FrameRecord, ids: dict, live, stamp: float, offset: float,
                      dropped: tuple) -> FrameEstimate:
    """The online core's record ``rec`` of a keyframe as the file's result has it (FORMAT.md
    covariance rule): ``ids`` slot -> track id, ``live(slot)`` False for a slot whose id was
    given to someone else (:class:`~hybrid_vb.stream_ids.JumpedIds`); ``stamp`` (s), ``offset``
    (s) from the step's due time, ``dropped`` the frame's unusable ids. A track whose position
    or covariance is not finite, or whose covariance is not positive definite, is left out."""
    pos, cov = {}, {}
    slots = sorted(filter(live, rec.positions), key=lambda n: ids[n])
    if slots:
        P = np.array([rec.positions[n] for n in slots])
        C = sym(np.array([rec.positions_cov[n] for n in slots]))
        ok = np.isfinite(P).all(-1) & np.isfinite(C).all((-1, -2))
        if ok.any():
            ok[ok] = np.linalg.eigvalsh(C[ok]).min(-1) > 0
        for n, p, c, good in zip(slots, P, C, ok):
            if good:
                pos[ids[n]], cov[ids[n]] = p, c
    rel_cov = {}
    for n, c in rec.rel_cov.items():
        c = sym(c)
        if live(n) and ids[n] in pos and is_spd(c):
            rel_cov[ids[n]] = c
    cam = rec.camera.copy()
    if rec.t == 0:  # the world origin by definition, as the file's result writes it
        from .result import _exact_origin

        cam = _exact_origin(cam[None])[0]
    return FrameEstimate(camera=cam, camera_cov=sym(rec.camera_cov),
                         positions=pos, positions_cov=cov, refine_failed=rec.refine_failed,
                         keyframe=True, timestamp=stamp, step=rec.t, offset=float(offset),
                         dropped=dropped, drift_variance=float(rec.drift_var),
                         yaw_drift_variance=float(rec.yaw_drift_var),
                         relative=_relative(cam, pos, rel_cov),
                         relative_cov=rel_cov)

def propagated(keys: list, stamp: float, dropped: tuple) -> FrameEstimate:
    """The last keyframe's estimate at ``stamp`` (s), at the last step's velocity: ``keys``
    the last one or two keyframes' ``(stamp, FrameEstimate)``, oldest first (one: held)."""
    t2, e2 = keys[-1]
    cam, pos = e2.camera.copy(), {i: p.copy() for i, p in e2.positions.items()}
    if len(keys) == 2:
        t1, e1 = keys[0]
        s = (stamp - t1) / (t2 - t1)
        cam = geo.pose_interpolate(e1.camera, e2.camera, s)
        for i, p in e2.positions.items():
            if i in e1.positions:
                pos[i] = (1.0 - s) * e1.positions[i] + s * p
    return FrameEstimate(camera=cam, camera_cov=e2.camera_cov.copy(), positions=pos,
                         positions_cov={i: c.copy() for i, c in e2.positions_cov.items()},
                         refine_failed=e2.refine_failed, keyframe=False, timestamp=stamp,
                         step=e2.step, offset=e2.offset, dropped=dropped,
                         drift_variance=e2.drift_variance,
                         yaw_drift_variance=e2.yaw_drift_variance,
                         relative=_relative(cam, pos, e2.relative_cov),
                         relative_cov={i: c.copy() for i, c in e2.relative_cov.items()})


def _relative(camera: np.ndarray, positions: dict, ids) -> dict:
    """id -> (2,): the positions of ``ids`` (those in ``positions``) in the ground frame of
    ``camera`` (3,) (FORMAT.md: x forward, y left)."""
    return {i: geo.transform_to(camera, positions[i]) for i in ids if i in positions}


def copy_estimate(e: FrameEstimate) -> FrameEstimate:
    """``e`` with its arrays copied: what the caller gets may be changed in place without
    touching the estimator's kept keyframes."""
    from dataclasses import replace

    def arrays(d: dict) -> dict:
        return {i: v.copy() for i, v in d.items()}

    return replace(e, camera=e.camera.copy(), camera_cov=e.camera_cov.copy(),
                   positions=arrays(e.positions), positions_cov=arrays(e.positions_cov),
                   relative=arrays(e.relative), relative_cov=arrays(e.relative_cov))
