"""A live stream gives back the slots of tracks nothing holds any more (hybrid_vb.slot_retire):
its work stays that of the tracks it holds however many ids its tracker hands out, a retired
id that comes back meets its old state (the estimates are bit for bit those of a stream that
never retires), and when the nodes run out the oldest retired ids are forgotten instead of an
error. The estimates it returns are the caller's to change."""

from pathlib import Path

import numpy as np
import pytest

import hybrid_vb.online_slots as online_slots
import hybrid_vb.slot_retire as slot_retire
import hybrid_vb.track_slots as track_slots
from hybrid_vb import OnlineEstimator
from hybrid_vb.smooth import Estimator

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "students_noisy.npz"


@pytest.fixture(scope="module")
def walk():
    d = np.load(EXAMPLE, allow_pickle=False)
    return (d["intrinsics"], tuple(int(v) for v in d["image_size"]), float(d["camera_height"]),
            float(d["dt"]), d["track_ids"], d["boxes"])


@pytest.fixture(scope="module")
def est():
    return Estimator(None)


def frames(walk, n):
    """The example's boxes for n frames (looping), ids in blocks of 6 frames: the walk's own
    ids, then 18 frames of ids new on every frame, then the walk's ids again (they come back
    after the window and the network's memory have let them go)."""
    _, _, _, dt, ids, B = walk
    for k in range(n):
        t = k % B.shape[0]
        off = 0 if (k // 6) % 4 == 0 else 5000 + 100 * k
        yield ({int(ids[j]) + off: B[t, j] for j in range(len(ids)) if np.isfinite(B[t, j]).all()},
               k * dt)


def test_retired_ids_come_back_to_their_state_and_nothing_changes(walk, est, monkeypatch):
    K, size, h = walk[:3]
    monkeypatch.setattr(slot_retire, "MIN_DEAD", 8)
    restored = []
    spy = online_slots.with_rows

    def counting(blank, rows):
        restored.append(len(rows))
        return spy(blank, rows)

    monkeypatch.setattr(online_slots, "with_rows", counting)
    a = OnlineEstimator(K, size, h, estimator=est)
    b = OnlineEstimator(K, size, h, estimator=est)
    b._retire = False
    for boxes, stamp in frames(walk, 60):
        ea, eb = a.update(boxes, stamp), b.update(boxes, stamp)
        assert set(ea.positions) == set(eb.positions)
        np.testing.assert_array_equal(ea.camera, eb.camera)
        np.testing.assert_array_equal(ea.camera_cov, eb.camera_cov)
        for i in ea.positions:
            np.testing.assert_array_equal(ea.positions[i], eb.positions[i])
            np.testing.assert_array_equal(ea.positions_cov[i], eb.positions_cov[i])
        assert set(ea.relative_cov) == set(eb.relative_cov)
        for i in ea.relative_cov:
            np.testing.assert_array_equal(ea.relative_cov[i], eb.relative_cov[i])
    assert sum(restored) > 0  # ids did come back out of retirement
    assert a._core.net.N < b._core.net.N / 2  # and slots went back
    assert len(a._core._retired_rows) > 0


def test_when_the_nodes_run_out_the_oldest_retired_ids_are_forgotten(walk, est, monkeypatch):
    K, size, h = walk[:3]
    monkeypatch.setattr(slot_retire, "MIN_DEAD", 8)
    monkeypatch.setattr(track_slots, "SLOT", 1000)  # nodes for 1000 tracks, not 10^6
    a = OnlineEstimator(K, size, h, estimator=est)
    seen = set()
    for boxes, stamp in frames(walk, 90):
        e = a.update(boxes, stamp)
        seen |= set(boxes)
        assert np.isfinite(e.camera).all()
    core = a._core
    assert len(seen) > 1000  # more ids than nodes, and no "more than ... tracks" error:
    forgotten = seen - set(core.tracks.slots) - set(core.tracks.retired)
    assert forgotten  # the oldest retired ones were forgotten
    nodes = set(core.tracks.slot_of) | set(core.tracks.retired.values())
    assert len(nodes) == len(core.tracks.slot_of) + len(core.tracks.retired)  # none shared
    assert max(nodes) < 1000
    assert set(core.heights.samples) <= nodes  # a forgotten id's heights went with it
    assert set(core._retired_rows) == set(core.tracks.retired)


def test_the_returned_estimate_is_the_callers_to_change(walk, est):
    K, size, h, dt, ids, B = walk
    a = OnlineEstimator(K, size, h, estimator=est)
    b = OnlineEstimator(K, size, h, estimator=est)

    def boxes(t):
        return {int(ids[j]): B[t, j] for j in range(len(ids)) if np.isfinite(B[t, j]).all()}

    for t in range(3):
        ea, eb = a.update(boxes(t), t * dt), b.update(boxes(t), t * dt)
    for arr in (ea.camera, ea.camera_cov, *ea.positions.values(), *ea.relative.values()):
        arr *= 100.0  # a caller scribbling on what it got
    ea, eb = a.update(boxes(3), 3 * dt - 0.2), b.update(boxes(3), 3 * dt - 0.2)
    assert not ea.keyframe  # propagated from the kept keyframes
    np.testing.assert_array_equal(ea.camera, eb.camera)
    for i in eb.positions:
        np.testing.assert_array_equal(ea.positions[i], eb.positions[i])


def test_a_gap_in_the_stream_warns_once_where_it_is(walk, est):
    """Frames 10-14 missing (2 s): frame 15 is a late keyframe, the network takes the gap as
    one step; the stream says so (StreamGapWarning), and a stream without a gap says nothing."""
    import warnings

    from hybrid_vb import StreamGapWarning

    K, size, h, dt, ids, B = walk

    def run(skip):
        a = OnlineEstimator(K, size, h, estimator=est)
        with warnings.catch_warnings(record=True) as got:
            warnings.simplefilter("always")
            for t in range(18):
                if t not in skip:
                    a.update({int(ids[j]): B[t, j] for j in range(len(ids))
                              if np.isfinite(B[t, j]).all()}, t * dt)
        return [w for w in got if issubclass(w.category, StreamGapWarning)]

    assert run(set()) == []
    gap = run(set(range(10, 15)))
    assert len(gap) == 1 and "comes 2.00 s after its 0.4 s step was due" in str(gap[0].message)
