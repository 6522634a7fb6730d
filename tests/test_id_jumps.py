"""A track id that jumps (hybrid_vb/id_jumps.py, hybrid_vb/stream_ids.py): the gate is blind to
the camera's turns and to people walking, sees an id handed to someone elsewhere, and the
stream then estimates that id as a new track: exactly the file whose column is split there."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb import geometry as geo
from hybrid_vb import id_jumps
from hybrid_vb.id_jumps import JumpGate, sequence_jumps
from hybrid_vb.sequence import load_sequence
from hybrid_vb.smooth import Estimator
from hybrid_vb.stream import OnlineEstimator
from hybrid_vb.stream_ids import FRESH_KEY

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
K = np.array([[800.0, 0, 640], [0, 800, 360], [0, 0, 1]])
H_CAM, H_PED = 1.6, 1.7


def boxes_of(world, pose, ids):
    """Boxes of people at ``world`` (M, 2) seen from camera ``pose`` [x, y, yaw], those in view
    (the whole box inside the 1280 x 720 image)."""
    q = np.asarray(geo.transform_to(pose, world))
    b = np.asarray(geo.box_from_ground(q, H_PED, 0.5, H_CAM, K))
    inside = (q[:, 0] > 1.0) & (b[:, 0] > 0) & (b[:, 2] < 1280) & (b[:, 3] < 719)
    return {i: b[m] for m, i in enumerate(ids) if inside[m]}


def walk(T=10, turn=0.25, seed=0):
    """Six people walking at 0.8 m/s 9-14 m in front of a camera that walks 1 m/s and turns
    ``turn`` rad one way, then the other, at every 0.4 s step: (people's world positions (T,
    6, 2), camera poses (T, 3))."""
    rng = np.random.default_rng(seed)
    start = np.c_[rng.uniform(9, 14, 6), rng.uniform(-2.5, 2.5, 6)]
    heading = rng.uniform(-np.pi, np.pi, 6)
    vel = 0.8 * np.c_[np.cos(heading), np.sin(heading)]
    t = np.arange(T)[:, None, None] * 0.4
    cam = np.c_[0.4 * np.arange(T), np.zeros(T), turn * (-1.0) ** np.arange(T)]
    return start + t * vel, cam


def test_the_camera_turning_and_people_walking_is_no_jump():
    for seed in range(5):
        people, cam = walk(seed=seed)
        gate = JumpGate(K, 720, H_CAM)
        judged = 0
        for t in range(len(cam)):
            boxes = boxes_of(people[t], cam[t], range(6))
            judged += len(gate.ratios(0.4 * t, gate.feet(boxes)))
            assert gate.judge(0.4 * t, boxes) == set(), seed
        assert judged >= 30  # most people judged at most steps


def test_an_id_handed_to_someone_on_the_other_side_is_a_jump():
    people, cam = walk(seed=0)
    gate = JumpGate(K, 720, H_CAM)
    for t in range(5):
        assert gate.judge(0.4 * t, boxes_of(people[t], cam[t], range(6))) == set()
    # a newcomer mirrored across the camera's axis, at the same range, takes id 2 (3 m or
    # more from where 2 walks: a camera's turn cannot make one of the other)
    now = people[5].copy()
    q = np.asarray(geo.transform_to(cam[5], now[2]))
    assert abs(q[1]) > 1.5
    now[2] = geo.transform_from(cam[5], q * [1.0, -1.0])
    boxes = boxes_of(now, cam[5], range(6))
    assert len(boxes) == 6
    assert gate.judge(2.0, boxes) == {2}
    # from then on the newcomer is id 2's track: walking on is no jump
    nxt = people[6].copy()
    nxt[2] = now[2] + [0.3, 0.0]
    assert gate.judge(2.4, boxes_of(nxt, cam[6], range(6))) == set()


def test_boxes_not_judged():
    people, cam = walk()
    gate = JumpGate(K, 720, H_CAM)
    b0, b1 = (boxes_of(people[t], cam[t], range(6)) for t in (0, 1))
    assert len(b0) == len(b1) == 6
    gate.judge(0.0, b0)
    assert len(gate.feet(b1)) == 6
    # a box the bottom border cut, and feet at the horizon, tell nothing
    cut = {i: np.r_[bb[:3], 720.0] for i, bb in b1.items()}
    assert gate.feet(cut) == {}
    assert gate.feet(b1, cut=set(range(6))) == {}
    assert gate.feet({0: np.array([600.0, 300, 640, 362])}) == {}
    # a track back after longer than MAX_GAP_S is not judged either
    assert gate.ratios(id_jumps.MAX_GAP_S + 0.5, gate.feet(b1)) == {}
    assert len(gate.ratios(id_jumps.MAX_GAP_S - 0.5, gate.feet(b1))) == 6


@pytest.fixture(scope="module")
def est():
    return Estimator(jump_gate=True)


def merged_and_split():
    """The Students example's first 16 frames with track 27's boxes (from frame 4, where it
    first appears) put into track 11's column (its last box at frame 3): a tracker that gave
    11's id to 27. And the same file with that column split at frame 4 by hand, the newcomer
    under the key the stream gives a jumped id."""
    seq = load_sequence(EXAMPLES / "students_noisy.npz").first_frames(16)
    seq = replace(seq, gt_camera=None, gt_positions=None, extras={})
    a, b, t = 11, 27, 4
    assert seq.observed[:t, a].any() and not seq.observed[t:, a].any()
    assert seq.observed[t, b] and not seq.observed[:t, b].any()
    boxes = seq.boxes.copy()
    boxes[t:, a] = boxes[t:, b]
    keep = np.array([k for k in range(seq.N) if k != b])
    merged = replace(seq, boxes=boxes[:, keep], track_ids=seq.track_ids[keep])
    ids = seq.track_ids.copy()
    ids[b] = FRESH_KEY
    split = replace(seq, track_ids=ids)
    return merged, split, list(keep).index(a), b, t


def test_the_gate_finds_the_handed_id_and_nothing_in_the_file():
    merged, split, a, _, t = merged_and_split()
    assert sequence_jumps(merged) == [(t, a)]
    assert sequence_jumps(split) == []


def test_a_jumped_id_is_estimated_as_the_file_split_there(est, monkeypatch):
    merged, split, a, b, t = merged_and_split()
    got, _, _ = est.run(merged, "rollout", True, estimate="batch")
    want, _, _ = est.run(split, "rollout", True, estimate="batch")
    np.testing.assert_allclose(got.camera, want.camera, rtol=0, atol=1e-9)
    for key in ("positions", "positions_cov", "raw_positions"):
        g, w = getattr(got, key), getattr(want, key)
        np.testing.assert_allclose(g[:t, a], w[:t, a], rtol=0, atol=1e-9, err_msg=key)
        np.testing.assert_allclose(g[t:, a], w[t:, b], rtol=0, atol=1e-9, err_msg=key)
    for key in ("rel_positions", "rel_positions_cov"):
        g, w = got.extras[key], want.extras[key]
        np.testing.assert_allclose(g[:t, a], w[:t, a], rtol=0, atol=1e-9, err_msg=key)
        np.testing.assert_allclose(g[t:, a], w[t:, b], rtol=0, atol=1e-9, err_msg=key)
    # without the gate (the default) the two people are one track: another estimate
    monkeypatch.setattr(est, "jump_gate", False)
    off, _, _ = est.run(merged, "rollout", True, estimate="batch")
    assert str(off.extras["jump_gate"]) == "off" and str(got.extras["jump_gate"]) == "on"
    assert np.abs(off.camera - got.camera).max() > 1e-3


def test_a_file_without_a_jump_is_as_without_the_gate(est, monkeypatch):
    seq = load_sequence(EXAMPLES / "students_noisy.npz").first_frames(12)
    on, _, _ = est.run(seq, "rollout", True, estimate="batch")
    monkeypatch.setattr(est, "jump_gate", False)
    off, _, _ = est.run(seq, "rollout", True, estimate="batch")
    np.testing.assert_array_equal(on.camera, off.camera)
    np.testing.assert_array_equal(on.positions, off.positions)


def test_the_live_stream_splits_a_jumped_id_and_retires_its_old_track(est):
    merged, _, a, _, t = merged_and_split()
    live = OnlineEstimator(merged.intrinsics, merged.image_size, merged.camera_height,
                           estimator=Estimator(), jump_gate=True)
    assert not OnlineEstimator(merged.intrinsics, merged.image_size, merged.camera_height,
                               estimator=Estimator()).jump_gate  # off by default
    with pytest.raises(ValueError, match="jump_gate must be True or False"):
        OnlineEstimator(merged.intrinsics, merged.image_size, merged.camera_height,
                        estimator=est, jump_gate="on")
    i = int(merged.track_ids[a])
    seen = []
    for f in range(merged.T):
        boxes = {int(merged.track_ids[n]): merged.boxes[f, n]
                 for n in np.flatnonzero(merged.observed[f])}
        e = live.update(boxes, 0.4 * f)
        seen.append(set(e.positions))
        if f >= t and i in boxes:
            # the id's position is the newcomer's, near where its box puts it
            q = np.asarray(geo.backproject_foot(boxes[i], merged.camera_height,
                                                merged.intrinsics))
            assert np.hypot(*(e.relative[i] - q)) < 1.5
    assert live._jumps.alias == {i: FRESH_KEY}
    assert all(i in s for s in seen[t:] if s)
    assert len(live._jumps.orphans) == 1


def test_jumped_ids_keys_orphans_and_columns():
    from types import SimpleNamespace

    from hybrid_vb.stream_ids import JumpedIds

    people, cam = walk(seed=0)
    ids = JumpedIds(SimpleNamespace(intrinsics=K, image_size=np.array([1280, 720]),
                                    camera_height=H_CAM), enabled=True)
    slots = {k: k for k in range(6)}  # key -> slot
    for t in range(5):
        ids.judge(0.4 * t, boxes_of(people[t], cam[t], range(6)), None, slots, t)
    assert ids.alias == {} and ids.key(2) == 2
    now = people[5].copy()
    now[2] = geo.transform_from(cam[5], np.asarray(geo.transform_to(cam[5], now[2])) * [1, -1])
    ids.judge(2.0, boxes_of(now, cam[5], range(6)), None, slots, 5)
    assert ids.key(2) == FRESH_KEY and ids.orphans == {2: 5}
    assert not ids.live(2) and ids.live(3)
    slots[FRESH_KEY] = 6
    cols = ids.columns({n: n if n < 6 else 2 for n in range(7)})  # slot -> column
    assert cols(4) == {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: 2}  # before the jump: both
    assert 2 not in cols(5) and cols(5)[6] == 2 and cols(9)[6] == 2
    ids.renumber({0: 0, 2: 1, 6: 2})  # slots given back and renumbered (a live stream)
    assert ids.orphans == {1: 5}
    # the gate off (the default): ids are keys, nothing judged
    off = JumpedIds(SimpleNamespace(intrinsics=K, image_size=np.array([1280, 720]),
                                    camera_height=H_CAM))
    off.judge(2.0, boxes_of(now, cam[5], range(6)), None, slots, 5)
    assert off.gate is None and off.alias == {} and off.key(2) == 2


def reference_ratio(q_a, q_b, others, gap, sigma):
    """The module docstring's median ratio of one track, term by term (``others``: [(p_a,
    p_b)] of the tracks seen at both frames; ``sigma``: the feet's depth noise)."""
    allow = id_jumps.SPEED * gap + id_jumps.SLACK
    r = [abs(np.hypot(*q_b) - np.hypot(*q_a))
         / (allow + id_jumps.NOISE * np.hypot(sigma(q_a), sigma(q_b)))]
    for p_a, p_b in others:
        def seen_from_j(q, p):
            ang = np.arctan2(p[1], p[0])  # the bearing of j: its frame's x axis
            return np.asarray(geo.transform_to(np.r_[p, ang], q))
        d = np.hypot(*(seen_from_j(q_b, p_b) - seen_from_j(q_a, p_a)))
        turn = np.hypot(*(q_b - p_b)) * id_jumps.CAMERA_SPEED * gap / max(np.hypot(*p_b), 1.0)
        sig = np.sqrt(sigma(q_a) ** 2 + sigma(q_b) ** 2 + sigma(p_a) ** 2 + sigma(p_b) ** 2)
        r.append(d / (id_jumps.SPEED * gap + allow + turn + id_jumps.NOISE * sig))
    return float(np.median(r))


def test_the_ratios_are_the_docstrings_term_by_term():
    rng = np.random.default_rng(5)
    gate = JumpGate(K, 720, H_CAM)
    sigma = lambda q: q[0] ** 2 * id_jumps.PIXEL_SIGMA / (K[1, 1] * H_CAM)  # noqa: E731
    frames = []
    for t in range(4):  # tracks come and go: each judged against its latest keyframe
        ids = [i for i in range(12) if rng.random() < 0.7]
        feet = {i: np.array([rng.uniform(2, 20), rng.uniform(-6, 6)]) for i in ids}
        got = gate.ratios(0.4 * t, feet)
        for i, q_b in feet.items():
            past = next(((s, f) for s, f in reversed(frames) if i in f), None)
            if past is None:
                assert i not in got
                continue
            s_a, f_a = past
            others = [(f_a[j], feet[j]) for j in feet if j != i and j in f_a]
            want = reference_ratio(f_a[i], q_b, others, 0.4 * t - s_a, sigma)
            assert got[i] == pytest.approx(want, rel=1e-12), (t, i)
        gate._frames.append((0.4 * t, feet))
        frames.append((0.4 * t, feet))


def test_smooth_jump_gate_option(tmp_path, capsys):
    from hybrid_vb.sequence import load_result, save_sequence
    from hybrid_vb.smooth import main as smooth_main

    merged, _, a, _, t = merged_and_split()
    src = save_sequence(merged, tmp_path / "merged.npz")
    outs = {}
    for gate in ("off", "on"):
        out = tmp_path / f"{gate}.result.npz"
        assert smooth_main([str(src), "--out", str(out), "--quiet", "--jump-gate", gate]) == 0
        outs[gate] = load_result(out)
        assert str(outs[gate].extras["jump_gate"]) == gate
    assert np.abs(outs["on"].camera - outs["off"].camera).max() > 1e-3
    # --skip-existing does not take a result of the other setting for this one
    out = tmp_path / "off.result.npz"
    assert smooth_main([str(src), "--out", str(out), "--quiet", "--jump-gate", "on",
                        "--skip-existing"]) == 0
    assert str(load_result(out).extras["jump_gate"]) == "on"
