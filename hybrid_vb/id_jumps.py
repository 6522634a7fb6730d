"""A track id that jumps: a tracker that gives a lost track's id to someone else
(:class:`JumpGate`).

Re-identifying trackers (DeepSORT and its kin) may hand the id of a person who left the view
to a newcomer seconds later, anywhere in the image. The estimator would tie the two people
into one track, and its constant-velocity factors would pull the camera towards the jump.
The gate judges each keyframe's boxes by what no turn of the camera changes. Each box's feet
are back-projected onto the ground (camera frame, :func:`hybrid_vb.geometry.backproject_foot`);
for a track ``k`` seen at an earlier keyframe ``a`` (at most :data:`MAX_GAP_S` ago) and again
now, every other track ``j`` seen at both frames gives the ratio

    |v_kj(now) - v_kj(a)|  /  (2 SPEED gap + SLACK + turn + NOISE sigma)

where ``v_kj`` is ``q_k - q_j`` in the frame whose x axis points at ``j`` (``q``: the feet; a
rotation of the camera moves both alike), ``turn = |q_k - q_j| CAMERA_SPEED gap / |q_j|`` bounds
what the camera's own step does to that bearing, and ``sigma`` is the feet's depth noise
(``depth^2 PIXEL_SIGMA / (fy camera_height)``) of the four boxes, added in quadrature; the
camera itself gives one more, ``| |q_k(now)| - |q_k(a)| | / (SPEED gap + SLACK + NOISE sigma)``.
People walk, so one ratio may be large; the **median** stays below :data:`THRESHOLD` for a track
that is one person. A median above it is a jump: from this keyframe on the id is estimated as a
new track (its earlier estimate stays as it was).

Boxes the bottom border cut and boxes whose feet lie within :data:`HORIZON_PX` of the horizon
row (depth unbounded) are not judged and do not serve as others. The constants were chosen on
val (docs/RESULTS.md, "A reused track id").
"""

from __future__ import annotations

import numpy as np

from . import geometry as geo

#: a track not seen for longer than this (s) is not judged when it comes back
MAX_GAP_S = 3.2
#: the terms of the ratio's allowance: m/s of each person's walk and of the camera's over the
#: gap, m, and depth sigmas
SPEED = 1.0
CAMERA_SPEED = 1.5
SLACK = 0.5
NOISE = 1.0
#: px of foot-row noise behind ``sigma``
PIXEL_SIGMA = 2.0
#: the median ratio above which a track's id is taken to have jumped
THRESHOLD = 1.4
#: feet this close to the horizon row (px) are not judged
HORIZON_PX = 4.0


def _in_bearing_frame(v, p):
    """``v`` (..., m, 2) in the frames whose x axes point along ``p`` (m, 2)."""
    u = p / np.maximum(np.hypot(*p.T), 1e-9)[:, None]
    c, s = u[:, 0], u[:, 1]
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], -1)


class JumpGate:
    """Remembers each track's ground feet at the keyframes of the last :data:`MAX_GAP_S`
    seconds and judges the tracks of a new keyframe (:meth:`judge`).

    ``intrinsics`` (3, 3), ``image_height`` (px) and ``camera_height`` (m): the (level)
    camera the boxes are in; ``threshold``: default :data:`THRESHOLD`."""

    def __init__(self, intrinsics, image_height: float, camera_height: float,
                 threshold: float | None = None):
        self.K = np.asarray(intrinsics, np.float64)
        self.image_height = float(image_height)
        self.camera_height = float(camera_height)
        self.threshold = float(THRESHOLD if threshold is None else threshold)
        self._frames: list[tuple[float, dict[int, np.ndarray]]] = []  # (stamp, id -> feet)

    def feet(self, boxes: dict, cut=None) -> dict[int, np.ndarray]:
        """Track id -> ground feet ``[x fwd, y left]`` (m, camera frame) of the boxes that can
        be judged (not cut at the bottom, feet below the horizon)."""
        cy = self.K[1, 2]
        ids = [i for i, b in boxes.items() if (cut is None or i not in cut)
               and b[3] < self.image_height - 1.0 and b[3] > cy + HORIZON_PX]
        if not ids:
            return {}
        q = np.asarray(geo.backproject_foot(np.array([boxes[i] for i in ids], np.float64),
                                            self.camera_height, self.K))
        return {i: q[n] for n, i in enumerate(ids)}

    def _sigma(self, q) -> np.ndarray:
        return np.asarray(q)[..., 0] ** 2 * PIXEL_SIGMA / (self.K[1, 1] * self.camera_height)

    def ratios(self, stamp: float, feet: dict) -> dict[int, float]:
        """Track id -> median ratio (the module's docstring) of each track in ``feet`` (this
        keyframe's, :meth:`feet`) seen at a remembered keyframe; nothing is remembered.
        Vectorised over the tracks last seen at the same keyframe and their others."""
        out: dict[int, float] = {}
        left = set(feet)
        for s_a, f_a in reversed(self._frames):  # each track against its latest keyframe
            if stamp - s_a > MAX_GAP_S + 1e-9 or not left:
                break
            ids = [i for i in feet if i in left and i in f_a]
            if not ids:
                continue
            left.difference_update(ids)
            others = [j for j in feet if j in f_a]
            out.update(zip(ids, self._medians(stamp - s_a, ids, others, f_a, feet)))
        return out

    def _medians(self, gap: float, ids, others, f_a: dict, feet: dict) -> list[float]:
        """The median ratios of tracks ``ids`` (seen at a keyframe ``gap`` s ago, ``f_a``, and
        now, ``feet``) against ``others`` (seen at both) and the camera."""
        qa = np.array([f_a[i] for i in ids])  # (n, 2)
        qb = np.array([feet[i] for i in ids])
        pa = np.array([f_a[j] for j in others]).reshape(-1, 2)  # (m, 2)
        pb = np.array([feet[j] for j in others]).reshape(-1, 2)
        sig_q = np.hypot(self._sigma(qa), self._sigma(qb))  # (n,)
        sig_p = np.hypot(self._sigma(pa), self._sigma(pb))  # (m,)
        cam = (np.abs(np.hypot(*qb.T) - np.hypot(*qa.T))
               / (SPEED * gap + SLACK + NOISE * sig_q))
        da, db = qa[:, None] - pa[None], qb[:, None] - pb[None]  # (n, m, 2)
        # k as seen from j, x along the camera's bearing of j: no camera turn in it, and a
        # person left of j cannot pass for one right of it
        va, vb = _in_bearing_frame(da, pa), _in_bearing_frame(db, pb)
        # the camera's own step turns that bearing: at most CAMERA_SPEED * gap / |p|
        turn = np.hypot(*np.moveaxis(db, -1, 0)) * CAMERA_SPEED * gap / np.maximum(
            np.hypot(*pb.T), 1.0)[None]
        sig = np.hypot(sig_q[:, None], sig_p[None])
        r = (np.hypot(*np.moveaxis(vb - va, -1, 0))
             / (2 * SPEED * gap + SLACK + turn + NOISE * sig))
        r[np.array(ids)[:, None] == np.array(others)[None]] = np.nan  # not against itself
        return np.nanmedian(np.concatenate([cam[:, None], r], 1), axis=1).tolist()

    def judge(self, stamp: float, boxes: dict, cut=None) -> set[int]:
        """The ids of ``boxes`` (id -> ``[u_min, v_min, u_max, v_max]`` of this keyframe, at
        ``stamp`` s) whose track jumped (median ratio above the threshold); this keyframe's
        feet are remembered (a jumped track's as the new one's)."""
        feet = self.feet(boxes, cut)
        jumped = {i for i, r in self.ratios(stamp, feet).items() if r > self.threshold}
        for i in jumped:  # the earlier feet were another person's
            for _, f in self._frames:
                f.pop(i, None)
        self._frames.append((float(stamp), feet))
        while self._frames and stamp - self._frames[0][0] > MAX_GAP_S + 1e-9:
            self._frames.pop(0)
        return jumped


def sequence_jumps(seq, threshold: float | None = None, cut=None) -> list[tuple[int, int]]:
    """``[(frame, column)]`` where :class:`JumpGate` finds a jump in a level sequence judged
    frame by frame at its own stamps (``t * dt``); ``cut`` (T, N) bool: boxes the bottom
    border cut (not judged)."""
    gate = JumpGate(seq.intrinsics, seq.image_size[1], seq.camera_height, threshold)
    col = {int(i): n for n, i in enumerate(seq.track_ids)}
    out = []
    for t in range(seq.T):
        ns = np.flatnonzero(np.isfinite(seq.boxes[t, :, 0]))
        boxes = {int(seq.track_ids[n]): seq.boxes[t, n] for n in ns}
        c = None if cut is None else {int(seq.track_ids[n]) for n in ns if cut[t, n]}
        for i in sorted(gate.judge(t * float(seq.dt), boxes, c)):
            out.append((t, col[i]))
    return out
