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

#: the stream (and with it the file path) judges ids (a switch for measuring it off)
ENABLED = True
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
    """``v`` (2,) in the frame whose x axis points along ``p`` (2,)."""
    c, s = p / max(float(np.hypot(*p)), 1e-9)
    return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])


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
        keyframe's, :meth:`feet`) seen at a remembered keyframe; nothing is remembered."""
        out = {}
        for i, q_b in feet.items():
            past = next(((s, f) for s, f in reversed(self._frames) if i in f), None)
            if past is None or stamp - past[0] > MAX_GAP_S + 1e-9:
                continue
            s_a, f_a = past
            q_a = f_a[i]
            gap = stamp - s_a
            # the camera as one of the others: its distance to the track
            sig = np.hypot(self._sigma(q_a), self._sigma(q_b))
            r = [abs(np.hypot(*q_b) - np.hypot(*q_a)) / (SPEED * gap + SLACK + NOISE * sig)]
            for j, p_b in feet.items():
                if j == i or j not in f_a:
                    continue
                p_a = f_a[j]
                sig = np.sqrt(self._sigma(q_a) ** 2 + self._sigma(q_b) ** 2
                              + self._sigma(p_a) ** 2 + self._sigma(p_b) ** 2)
                # k as seen from j, x along the camera's bearing of j: no camera turn in it,
                # and a person left of j cannot pass for one right of it
                v_a = _in_bearing_frame(q_a - p_a, p_a)
                v_b = _in_bearing_frame(q_b - p_b, p_b)
                # the camera's own step turns that bearing: at most CAMERA_SPEED * gap / |p|
                turn = np.hypot(*(q_b - p_b)) * CAMERA_SPEED * gap / max(np.hypot(*p_b), 1.0)
                r.append(float(np.hypot(*(v_b - v_a)))
                         / (2 * SPEED * gap + SLACK + turn + NOISE * sig))
            out[i] = float(np.median(r))
        return out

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
