"""A box the image's bottom border cut is made whole for the network and the factors
(``cut_boxes.TrackAspects``, ``SmootherConfig.extend_cut``): exact for a person the renderer's
model draws, from the track's own whole boxes; the assumed shape before one; nothing moves on a
file without a cut box."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb import OnlineEstimator
from hybrid_vb import geometry as geo
from hybrid_vb.cut_boxes import PEDESTRIAN_WIDTH, TrackAspects, whole_sequence
from hybrid_vb.model.stream_engine import StreamEngine
from hybrid_vb.sequence import load_sequence
from hybrid_vb.track_heights import Camera

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
K = np.array([[700.0, 0, 640], [0, 720.0, 360], [0, 0, 1]])
W, H = 1280, 720
CAM = Camera(K, np.array([W, H]), 1.4, 1.7)


def person_box(depth, lateral=0.3, height=1.83, width=0.61):
    return np.asarray(geo.box_from_ground(np.array([depth, lateral]), height, width, 1.4, K))


def test_a_cut_box_is_made_whole_by_the_tracks_own_shape_exactly():
    """Boxes of one person (1.83 m x 0.61 m, not the assumed shape) walking closer; the
    nearest reaches past the bottom border and a detector cuts it at row 720: made whole, it
    is the box the person's whole image has, to rounding."""
    a = TrackAspects(CAM)
    for depth in (9.0, 7.0, 5.0, 4.0):
        box = person_box(depth)
        assert box[3] < H and box[0] > 1 and box[2] < W - 1
        a.observe(7, box)
    assert a.aspect(7) == pytest.approx(720 * 1.83 / (700 * 0.61), rel=1e-12)
    near = person_box(1.6)
    assert near[3] > H + 50
    cut = near.copy()
    cut[3] = H
    np.testing.assert_allclose(a.whole(7, cut), near, rtol=0, atol=1e-9)
    # never above the cut: a box that only grazes the border keeps its bottom
    graze = person_box(4.0)
    graze[3] = graze[3] + 30
    assert a.whole(7, graze)[3] == graze[3]


def test_before_a_whole_box_the_assumed_shape_and_no_border_box_counts():
    a = TrackAspects(CAM)
    assert a.aspect(1) == pytest.approx(720 / 700 * 1.7 / PEDESTRIAN_WIDTH)
    for box in ([0.0, 100, 60, 400], [1250, 100, W, 400], [600, 0.5, 660, 300], [5, 5, 5, 9]):
        a.observe(1, np.array(box))  # cut by the left, right or top border, or no width
    assert 1 not in a.samples
    a.observe(1, np.array([600.0, 100, 700, 400]))
    a.forget(1)
    assert a.aspect(1) == a.default


def _network_boxes(monkeypatch):
    seen = []
    real = StreamEngine.set_frame

    def spy(self, t, boxes):
        seen.append({n: np.array(b) for n, b in boxes.items()})
        return real(self, t, boxes)

    monkeypatch.setattr(StreamEngine, "set_frame", spy)
    return seen


@pytest.fixture(scope="module")
def estimator():
    from hybrid_vb.smooth import Estimator

    return Estimator()


@pytest.mark.parametrize("extend", [True, False])
def test_the_live_api_hands_the_network_the_whole_box(monkeypatch, estimator, extend):
    """A track seen whole at 5 m, then cut by the border at 1.6 m: with ``extend_cut`` the
    network reads its whole box, without it the cut one; either way the cut box gives no
    height sample (the track keeps the one of its whole box)."""
    seen = _network_boxes(monkeypatch)
    monkeypatch.setattr(estimator, "smoother_cfg",
                        replace(estimator.smoother_cfg, extend_cut=extend))
    est = OnlineEstimator(K, (W, H), 1.4, pedestrian_height=1.7, estimator=estimator)
    far, near = person_box(5.0), person_box(1.6)
    cut = near.copy()
    cut[3] = H
    est.update({3: far}, 0.0)
    est.update({3: cut}, 0.4)
    assert len(seen) == 2 and list(seen[-1]) == [0]  # track 3 in slot 0
    if extend:
        np.testing.assert_allclose(seen[-1][0], near, atol=1e-9)
    else:
        np.testing.assert_array_equal(seen[-1][0], cut)
    assert [len(s) for s in est._core.heights.samples.values()] == [1]


def test_a_file_without_a_cut_box_gives_the_same_estimate_either_way(monkeypatch, estimator):
    seq = load_sequence(EXAMPLES / "students_noisy.npz").first_frames(8)
    on, _, _ = estimator.run(seq, "rollout", True, estimate="batch")
    monkeypatch.setattr(estimator, "smoother_cfg",
                        replace(estimator.smoother_cfg, extend_cut=False))
    off, _, _ = estimator.run(seq, "rollout", True, estimate="batch")
    for key in ("camera", "positions", "raw_camera", "raw_positions"):
        np.testing.assert_array_equal(getattr(on, key), getattr(off, key))


def _clipped(seq):
    boxes = seq.boxes.copy()
    boxes[..., 3] = np.minimum(boxes[..., 3], seq.image_size[1])
    return replace(seq, boxes=boxes)


def test_a_whole_sequence_restores_an_ideal_render_exactly():
    """hotel_ideal's boxes (exact renders: one shape per person) clipped to the image: the
    8 that reached past the bottom come back as drawn, each flagged cut, the others are
    untouched; a file with no cut box is returned as it is."""
    seq = load_sequence(EXAMPLES / "hotel_ideal.npz")
    H = seq.image_size[1]
    past = (seq.boxes[..., 3] > H) & seq.observed
    assert past.sum() == 8
    clipped = _clipped(seq)
    whole = whole_sequence(clipped)
    obs = seq.observed
    np.testing.assert_allclose(whole.boxes[obs], seq.boxes[obs], rtol=0, atol=1e-9)
    assert not np.allclose(clipped.boxes[obs], seq.boxes[obs])
    cut = whole.extras["bottom_cut"]
    assert cut.shape == (seq.T, seq.N) and (cut >= past).all() and not (cut & ~obs).any()
    short = seq.first_frames(5)  # no box within 1 px of the bottom row
    assert whole_sequence(short) is short


def test_a_whole_sequence_gives_the_boxes_the_stream_hands_the_network(monkeypatch, estimator):
    """eth_noisy clipped (21 boxes cut): frame by frame, the boxes the file's network alone
    reads through the stream are those of :func:`whole_sequence`."""
    seq = _clipped(load_sequence(EXAMPLES / "eth_noisy.npz").without_ground_truth())
    whole = whole_sequence(seq)
    assert whole.extras["bottom_cut"].sum() >= 21
    seen = _network_boxes(monkeypatch)
    estimator.run(seq, "rollout", False)
    assert len(seen) == seq.T
    for t, boxes in enumerate(seen):
        got = np.array(sorted(map(tuple, boxes.values())))
        want = np.array(sorted(map(tuple, whole.boxes[t][seq.observed[t]])))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


@pytest.mark.parametrize("extend", [True, False])
def test_the_one_step_protocol_reads_the_whole_box(monkeypatch, estimator, extend):
    """The one-step protocol's network reads a sequence as a whole: with ``extend_cut`` its
    estimate of hotel_ideal clipped to the image is, bit for bit, its estimate of the file as
    drawn; without, another one."""
    seq = load_sequence(EXAMPLES / "hotel_ideal.npz")
    monkeypatch.setattr(estimator, "one_step_cfg",
                        replace(estimator.one_step_cfg, extend_cut=extend))
    drawn, _, _ = estimator.run(seq, "one-step", True)
    clipped, _, _ = estimator.run(_clipped(seq), "one-step", True)
    same = [np.array_equal(getattr(drawn, k), getattr(clipped, k), equal_nan=True)
            for k in ("raw_camera", "raw_positions")]
    assert same == [extend, extend]
    assert np.isfinite(clipped.camera).all()


def test_a_box_cut_at_a_side_or_the_top_is_made_whole_by_the_tracks_shape():
    """The person of the first test seen whole, then cut by the left, the right or the top
    border: each comes back as the whole person's box; two cut sides, or a side and the top,
    are left as they are (neither the width nor the height is whole)."""
    a = TrackAspects(CAM)
    for depth in (9.0, 7.0, 5.0):
        a.observe(7, person_box(depth))
    for lateral, edge, border in ((2.6, 0, 0.0), (-2.6, 2, W)):
        whole = person_box(3.0, lateral)
        assert (whole[0] < 0) if edge == 0 else (whole[2] > W)
        cut = whole.copy()
        cut[edge] = border
        np.testing.assert_allclose(a.mend_sides(7, cut), whole, rtol=0, atol=1e-9)
    low = Camera(K, np.array([W, H]), 0.3, 1.7)
    tall = np.asarray(geo.box_from_ground(np.array([2.0, 0.3]), 1.83, 0.61, 0.3, K))
    assert tall[1] < 0 < tall[3] < H
    b = TrackAspects(low)
    for depth in (9.0, 7.0):
        b.observe(1, np.asarray(geo.box_from_ground(np.array([depth, 0.3]), 1.83, 0.61, 0.3, K)))
    cut = tall.copy()
    cut[1] = 0.0
    np.testing.assert_allclose(b.mend_sides(1, cut), tall, rtol=0, atol=1e-9)
    both = np.array([0.0, 100.0, W, 400.0])
    corner = np.array([0.0, 0.0, 80.0, 400.0])
    inside = person_box(5.0)
    for box in (both, corner, inside):
        np.testing.assert_array_equal(a.mend_sides(7, box), box)
