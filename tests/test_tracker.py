"""The SORT tracker on synthetic boxes with known answers."""

import numpy as np
import pytest

from hybrid_vb.data.tracker import (
    SortTracker,
    TrackerConfig,
    identity_stats,
    iou_matrix,
    track,
)
from hybrid_vb.errors import ConfigError


def box(u, v, w=40.0, h=100.0):
    """Box (4,) px centred at (u, v)."""
    return np.array([u - w / 2, v - h / 2, u + w / 2, v + h / 2])


def test_iou_matrix():
    a = np.array([box(0, 0), box(100, 0)])
    b = np.array([box(0, 0), box(20, 0), box(500, 500)])
    iou = iou_matrix(a, b)
    assert iou.shape == (2, 3)
    assert iou[0, 0] == pytest.approx(1.0)
    assert iou[0, 1] == pytest.approx(1 / 3)  # half the width overlaps: 0.5 / 1.5
    assert iou[0, 2] == 0.0 and iou[1, 0] == 0.0


def test_two_crossing_tracks_keep_their_ids():
    """Constant velocities, paths crossing in u with half the height overlapping (IoU 1/3 of
    the two boxes at the crossing): each keeps its id before and after."""
    T = 40
    dets, truth = [], []
    for t in range(T):
        a, b = box(100 + 10 * t, 300), box(500 - 10 * t, 350)
        order = [1, 0] if t % 3 == 0 else [0, 1]  # the input order does not matter
        dets.append(np.array([a, b])[order])
        truth.append(np.array(order))
    out = track(dets, TrackerConfig())
    per_person = {0: set(), 1: set()}
    for t in range(T):
        if t < 2:  # min_hits = 3: the first two detections of a track are not reported
            assert (out[t] == -1).all()
            continue
        for d in range(2):
            per_person[int(truth[t][d])].add(int(out[t][d]))
    assert len(per_person[0]) == 1 and len(per_person[1]) == 1
    assert per_person[0] != per_person[1]


@pytest.mark.parametrize("max_age", [1, 3])
def test_gap_longer_than_max_age_fragments_the_track(max_age):
    cfg = TrackerConfig(max_age=max_age, min_hits=3)

    def run(gap):
        dets = []
        for t in range(30):
            hidden = 10 <= t < 10 + gap
            dets.append(np.zeros((0, 4)) if hidden else box(100 + 8 * t, 300)[None])
        return [o[0] if o.size else None for o in track(dets, cfg)]

    same = run(max_age)  # survives: predicted along its velocity through the gap
    assert len({i for i in same[2:] if i is not None}) == 1
    split = run(max_age + 1)  # deleted: the returning person gets a new id
    before = {i for i in split[2:10]}
    after = [i for i in split[10 + max_age + 1:]]
    assert len(before) == 1 and -1 not in before
    assert after[:2] == [-1, -1]  # the new track must be confirmed again
    assert len(set(after[2:])) == 1 and after[2] not in before and after[2] >= 0


def test_spurious_detections_are_never_reported():
    dets = [box(600, 300)[None] for _ in range(20)]
    # one spurious detection far away at frame 7, a two-frame one at 12-13 (min_hits = 3)
    dets[7] = np.array([box(600, 300), box(100, 100)])
    dets[12] = np.array([box(600, 300), box(1000, 500)])
    dets[13] = np.array([box(600, 300), box(1000, 500)])
    out = track(dets, TrackerConfig(min_hits=3))
    assert out[7][1] == -1 and out[12][1] == -1 and out[13][1] == -1
    assert len({int(o[0]) for o in out[2:]}) == 1


def test_min_hits_one_reports_at_once_and_ids_are_unique_per_frame():
    rng = np.random.default_rng(0)
    dets = [np.array([box(u, v) for u, v in rng.uniform(0, 1000, (5, 2))]) for _ in range(10)]
    out = track(dets, TrackerConfig(min_hits=1))
    for o in out:
        assert (o >= 0).all() and np.unique(o).size == o.size


def test_deterministic():
    rng = np.random.default_rng(3)
    dets = []
    for t in range(30):
        n = rng.integers(0, 6)
        c = rng.uniform(0, 800, (n, 2)) + 5 * t
        dets.append(np.array([box(u, v) for u, v in c]).reshape(-1, 4))
    a, b = track(dets), track(dets)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    tr = SortTracker()
    for d, x in zip(dets, a):
        np.testing.assert_array_equal(tr.update(d), x)


def test_config_validated():
    with pytest.raises(ConfigError, match="min_hits"):
        TrackerConfig(min_hits=0)
    with pytest.raises(ConfigError, match="iou_threshold"):
        TrackerConfig(iou_threshold=1.5)
    keys = TrackerConfig().to_extras()
    assert set(keys) == {"tracker_max_age", "tracker_min_hits", "tracker_iou_threshold"}


def test_identity_stats():
    ident = np.array([[5, -2, -1],
                      [5, 7, -1],
                      [7, -1, -2],
                      [7, 5, -2]])
    s = identity_stats(ident)
    # column 0: 5 -> 7 (one switch); column 1: 7, FP, 5 (one switch, FP ignored)
    assert s == {"entries": 9, "false_positives": 3, "persons": 2, "person_tracks": 4,
                 "id_switches": 2, "switched_tracks": 2}
