"""A SORT multi-object tracker (Bewley et al. 2016, "Simple Online and Realtime Tracking").

Detections are boxes ``[u_min, v_min, u_max, v_max]`` in pixels, one array ``(D_t, 4)`` per
frame (frames are the time unit: ``max_age`` and ``min_hits`` count frames). Per track a
constant-velocity Kalman filter (filterpy) runs on ``z = [u, v, s, r]`` — box centre (px), area
``s`` (px^2) and aspect ``r = w / h`` — with state ``[u, v, s, r, du, dv, ds]`` and SORT's
published noise settings. Each frame the tracks are predicted, detections are assigned to them
by the Hungarian algorithm (``scipy.optimize.linear_sum_assignment``) on the IoU of the
detection and the predicted box, and an assignment with IoU below ``iou_threshold`` is refused.
An unmatched detection starts a new track with the next id (0, 1, 2, ... in order of birth).

Track life cycle (decided here; SORT's own code differs in two details, noted):

- A new track is *tentative*. It is *confirmed* at its ``min_hits``-th hit, provided it was
  matched in every frame since its birth; a tentative track that misses a frame is deleted
  (as in Deep SORT). SORT proper keeps it but restarts its hit streak.
- Only confirmed tracks are reported. A detection assigned to a tentative track is reported
  as ``-1``: the tracker never outputs it (the box is, in effect, missed). The first
  ``min_hits - 1`` detections of every track are therefore never reported. (SORT also reports
  every track during the first ``min_hits`` frames of a video; this tracker does not.)
- A confirmed track stays confirmed; it survives up to ``max_age`` consecutive frames without a
  detection (predicted only) and is deleted at the ``max_age + 1``-th. A person seen again
  after that gets a new id (a fragmented track). SORT proper re-requires ``min_hits``
  consecutive hits after any gap before it reports the track again.

Everything is deterministic: no random numbers, and ties in the assignment are broken by
scipy's deterministic solver on the same input order.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import ConfigError


@dataclass(frozen=True)
class TrackerConfig:
    """SORT's three parameters; the defaults are the paper's."""

    max_age: int = 1  # frames a confirmed track survives without a matched detection
    min_hits: int = 3  # consecutive hits (from its birth) before a track is reported
    iou_threshold: float = 0.3  # minimum IoU of detection and predicted box to match

    def __post_init__(self):
        if self.max_age < 0:
            raise ConfigError(f"tracker max_age must be >= 0 frames, got {self.max_age}")
        if self.min_hits < 1:
            raise ConfigError(f"tracker min_hits must be >= 1, got {self.min_hits}")
        if not 0.0 <= self.iou_threshold <= 1.0:
            raise ConfigError(f"tracker iou_threshold must lie in [0, 1], got "
                              f"{self.iou_threshold}")

    def to_extras(self) -> dict[str, np.ndarray]:
        """``tracker_*`` keys for a sequence file."""
        return {f"tracker_{k}": np.array(v) for k, v in asdict(self).items()}


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union ``(A, B)`` of boxes ``a (A, 4)`` and ``b (B, 4)`` (pixels)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)[:, None, :]
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)[None, :, :]
    w = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0, None)
    h = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0, None)
    inter = w * h
    area_a = (a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
    area_b = (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
    union = area_a + area_b - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def box_to_z(box: np.ndarray) -> np.ndarray:
    """``[u_min, v_min, u_max, v_max]`` (px) -> measurement ``[u, v, s, r]`` (4, 1)."""
    w, h = box[2] - box[0], box[3] - box[1]
    return np.array([[box[0] + w / 2], [box[1] + h / 2], [w * h], [w / h]])


def x_to_box(x: np.ndarray) -> np.ndarray:
    """Kalman state ``[u, v, s, r, ...]`` -> box ``[u_min, v_min, u_max, v_max]`` (4,) px;
    NaN where the area or aspect is not positive."""
    u, v, s, r = (float(x[i, 0]) for i in range(4))
    if not (s > 0 and r > 0):
        return np.full(4, np.nan)
    w = np.sqrt(s * r)
    h = s / w
    return np.array([u - w / 2, v - h / 2, u + w / 2, v + h / 2])


class _Track:
    """One SORT track: its Kalman filter and its life-cycle counters."""

    def __init__(self, box: np.ndarray, track_id: int, min_hits: int):
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=7, dim_z=4)
        kf.F = np.eye(7)
        kf.F[0, 4] = kf.F[1, 5] = kf.F[2, 6] = 1.0  # constant velocity of u, v and s
        kf.H = np.eye(4, 7)
        # SORT's settings (pixels, frames): R = diag(1, 1, 10, 10); a broad prior on the
        # unobserved velocities; little process noise on the velocities and the area rate
        kf.R[2:, 2:] *= 10.0
        kf.P[4:, 4:] *= 1000.0
        kf.P *= 10.0
        kf.Q[-1, -1] *= 0.01
        kf.Q[4:, 4:] *= 0.01
        kf.x[:4] = box_to_z(box)
        self.kf = kf
        self.id = track_id
        self.hits = 1
        self.time_since_update = 0
        self.confirmed = min_hits <= 1

    def predict(self) -> np.ndarray:
        """Advance one frame; returns the predicted box (4,) px (NaN if degenerate)."""
        if self.kf.x[6, 0] + self.kf.x[2, 0] <= 0:
            self.kf.x[6, 0] = 0.0  # the area would turn negative
        self.kf.predict()
        self.time_since_update += 1
        return x_to_box(self.kf.x)

    def update(self, box: np.ndarray, min_hits: int) -> None:
        self.kf.update(box_to_z(box))
        self.hits += 1
        self.time_since_update = 0
        if self.hits >= min_hits:
            self.confirmed = True


class SortTracker:
    """Online SORT: call :meth:`update` once per frame, in order (also for empty frames)."""

    def __init__(self, cfg: TrackerConfig | None = None):
        self.cfg = cfg or TrackerConfig()
        self.tracks: list[_Track] = []
        self.next_id = 0

    def update(self, detections: np.ndarray) -> np.ndarray:
        """Associate one frame's ``detections (D, 4)`` (px, finite, positive width and height).

        Returns ``(D,)`` int: the id of the confirmed track each detection was assigned to, or
        ``-1`` where the detection's track is still tentative (not reported).
        """
        from scipy.optimize import linear_sum_assignment

        cfg = self.cfg
        dets = np.asarray(detections, dtype=np.float64).reshape(-1, 4)
        predicted = [trk.predict() for trk in self.tracks]
        keep = [i for i, p in enumerate(predicted) if np.isfinite(p).all()]
        self.tracks = [self.tracks[i] for i in keep]
        pred = np.array([predicted[i] for i in keep]).reshape(-1, 4)

        det_track = np.full(dets.shape[0], -1, dtype=np.int64)  # index into self.tracks
        if dets.shape[0] and pred.shape[0]:
            iou = iou_matrix(dets, pred)
            rows, cols = linear_sum_assignment(-iou)
            ok = iou[rows, cols] >= cfg.iou_threshold
            det_track[rows[ok]] = cols[ok]
        matched = np.zeros(len(self.tracks), dtype=bool)
        for d in np.flatnonzero(det_track >= 0):
            k = int(det_track[d])
            self.tracks[k].update(dets[d], cfg.min_hits)
            matched[k] = True

        survivors = []
        for k, trk in enumerate(self.tracks):
            if matched[k] or (trk.confirmed and trk.time_since_update <= cfg.max_age):
                survivors.append(trk)
        out = np.full(dets.shape[0], -1, dtype=np.int64)
        for d in range(dets.shape[0]):
            if det_track[d] >= 0:
                trk = self.tracks[int(det_track[d])]
            else:
                trk = _Track(dets[d], self.next_id, cfg.min_hits)
                self.next_id += 1
                survivors.append(trk)
            if trk.confirmed:
                out[d] = trk.id
        self.tracks = survivors
        return out


def track(detections: list[np.ndarray], cfg: TrackerConfig | None = None) -> list[np.ndarray]:
    """Run SORT over a whole sequence.

    Parameters
    ----------
    detections : list of ndarray (D_t, 4)
        Per frame t (consecutive frames), the detections ``[u_min, v_min, u_max, v_max]`` in
        pixels, in any order; an empty frame is a ``(0, 4)`` array.
    cfg : TrackerConfig

    Returns
    -------
    list of ndarray (D_t,) int
        Per frame, the track id of each detection (ids >= 0, unique within a frame), ``-1``
        where the tracker does not report it (its track is not yet confirmed).
    """
    tracker = SortTracker(cfg)
    return [tracker.update(d) for d in detections]


def identity_stats(identity: np.ndarray) -> dict[str, int]:
    """Identity bookkeeping of one tracked sequence against the truth.

    ``identity (T, N)`` int: per frame and track column, the true person id behind the
    reported box (>= 0), ``-1`` for a false positive, ``-2`` (any other negative) unobserved.

    Returns counts: ``entries`` (observed), ``false_positives`` (entries of -1), ``persons``
    (distinct true ids), ``person_tracks`` (sum over persons of the number of track columns
    that hold them: ``person_tracks / persons`` is the mean fragmentation), ``id_switches``
    (changes of a column's identity from one true person to another over its observed frames,
    false positives in between ignored) and ``switched_tracks`` (columns with at least one).
    """
    identity = np.asarray(identity, dtype=np.int64)
    real = identity >= 0
    pairs = {(int(p), n) for n in range(identity.shape[1]) for p in identity[real[:, n], n]}
    switches, switched = 0, 0
    for n in range(identity.shape[1]):
        seq = identity[real[:, n], n]
        k = int(np.count_nonzero(seq[1:] != seq[:-1]))
        switches += k
        switched += k > 0
    return {"entries": int((identity >= -1).sum()),
            "false_positives": int((identity == -1).sum()),
            "persons": len({p for p, _ in pairs}), "person_tracks": len(pairs),
            "id_switches": switches, "switched_tracks": switched}
