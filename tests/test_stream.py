"""Issue 16, the streaming API: one frame in, one estimate out, the same numbers as the file
path; bad arguments refused without a trace on the state; the package import stays cheap."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb.clock import KeyframeClock
from hybrid_vb.data.mot import camera_intrinsics, mot_to_sequence, read_mot
from hybrid_vb.feed import frame_boxes
from hybrid_vb.framerate import compose_odometry, plan_keyframes
from hybrid_vb.sequence import load_result, load_sequence, save_sequence
from hybrid_vb.smooth import Estimator
from hybrid_vb.smooth import main as smooth_main
from hybrid_vb.stream import OnlineEstimator, StreamInputError, _compose

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
MOT = EXAMPLES / "students_25fps.mot.txt"


@pytest.fixture(scope="module")
def est():
    return Estimator()


def students(T=14, permute=True):
    """The Students example cut to T frames, its columns shuffled (so that the stream's
    slots, given out in order of first appearance, are not the file's columns)."""
    seq = load_sequence(EXAMPLES / "students_noisy.npz")
    p = np.random.default_rng(3).permutation(seq.N) if permute else np.arange(seq.N)
    return replace(seq, boxes=seq.boxes[:T, p], track_ids=seq.track_ids[p],
                   gt_camera=seq.gt_camera[:T], gt_positions=seq.gt_positions[:T, p],
                   frame_ids=seq.frame_ids[:T], extras={})


def mot25(T=71, odometry=True):
    """The shipped 25 fps MOT walk cut to T frames, with wheel-like odometry readings (some
    missing, one yaw-only) so that the readings between keyframes are composed."""
    seq = mot_to_sequence(read_mot(MOT), fps=25, intrinsics=camera_intrinsics(369.5, 369.5,
                                                                            640, 360),
                          image_size=(1280, 720), camera_height=1.6)
    seq = replace(seq, boxes=seq.boxes[:T], frame_ids=seq.frame_ids[:T], extras={})
    if odometry:
        rng = np.random.default_rng(0)
        odo = np.column_stack([np.full(T - 1, 0.048), rng.normal(0, 0.002, T - 1),
                               rng.normal(0, 0.002, T - 1)])
        odo[T // 3:T // 3 + 2] = np.nan
        odo[(2 * T) // 3, :2] = np.nan
        seq = replace(seq, odometry=odo, odometry_sigma=np.array([0.01, 0.01, 0.004]))
    return seq


def stream_arrays(est, seq, refine, **kw):
    """Feed ``seq`` frame by frame; arrays (T, ...) of the estimates, columns as the file's."""
    wheel = seq.odometry is not None and bool(np.isfinite(seq.odometry).all(1).any())
    o = OnlineEstimator(seq.intrinsics, seq.image_size, seq.camera_height,
                        seq.pedestrian_height, refine=refine, estimator=est,
                        wheel_odometry=wheel, **kw)
    col = {int(i): n for n, i in enumerate(seq.track_ids)}
    T, N = seq.T, seq.N
    out = {"camera": np.full((T, 3), np.nan), "camera_cov": np.full((T, 3, 3), np.nan),
           "positions": np.full((T, N, 2), np.nan), "positions_cov": np.full((T, N, 2, 2), np.nan),
           "keyframe": np.zeros(T, bool), "refine_failed": np.zeros(T, bool),
           "drift_variance": np.zeros(T), "rel_positions": np.full((T, N, 2), np.nan),
           "rel_positions_cov": np.full((T, N, 2, 2), np.nan)}
    for i in range(T):
        odo = None if seq.odometry is None or i == 0 else (seq.odometry[i - 1],
                                                           seq.odometry_sigma)
        e = o.update(frame_boxes(seq, i), i * float(seq.dt), odo)
        out["camera"][i], out["camera_cov"][i] = e.camera, e.camera_cov
        out["keyframe"][i], out["refine_failed"][i] = e.keyframe, e.refine_failed
        out["drift_variance"][i] = e.drift_variance
        for tid, p in e.positions.items():
            out["positions"][i, col[tid]] = p
            out["positions_cov"][i, col[tid]] = e.positions_cov[tid]
        for tid, p in e.relative.items():
            out["rel_positions"][i, col[tid]] = p
            out["rel_positions_cov"][i, col[tid]] = e.relative_cov[tid]
    return out


def assert_same(a, b, what):
    assert np.array_equal(np.isnan(a), np.isnan(b)), what
    ok = np.isfinite(a)
    np.testing.assert_allclose(a[ok], b[ok], rtol=0, atol=1e-9, err_msg=what)


@pytest.mark.parametrize("make", [students, mot25], ids=["0.4s-shuffled", "25fps-odometry"])
def test_frame_by_frame_equals_the_file(est, tmp_path, make):
    seq = make()
    src = save_sequence(seq, tmp_path / "s.npz")
    out = tmp_path / "r.npz"
    assert smooth_main([str(src), "--out", str(out), "--quiet",
                        "--estimate", "online"]) == 0
    res = load_result(out)
    for refine, pre in ((True, ""), (False, "raw_")):
        s = stream_arrays(est, seq, refine)
        key = res.extras["keyframe"]
        assert np.array_equal(s["keyframe"], key)
        assert key.sum() == (seq.T if seq.dt == 0.4 else 8)
        file = {"camera": getattr(res, pre + "camera"),
                "positions": getattr(res, pre + "positions"),
                "camera_cov": res.camera_cov if refine else res.extras["raw_camera_cov"],
                "positions_cov": res.positions_cov if refine else
                res.extras["raw_positions_cov"]}
        for k, v in file.items():
            assert_same(s[k][key], v[key], f"{k}, refine={refine}")
        if refine:
            assert np.array_equal(s["refine_failed"][key], res.extras["refine_failed"][key])
            # the common drift term inside the covariances, the file's and the stream's
            d = res.extras["drift_variance"]
            assert_same(s["drift_variance"][key], d[key], "drift_variance")
            assert d[key][-1] > d[key][1] > 0
            for k in ("rel_positions", "rel_positions_cov"):  # each track seen from the camera
                assert_same(s[k][key], res.extras[k][key], k)
            assert np.isfinite(s["rel_positions"][key]).any()
        else:
            assert not s["drift_variance"].any() and np.isnan(s["rel_positions"]).all()
        assert np.isfinite(s["positions"][key]).any()


def test_results_depend_on_the_ids_order_not_their_values_nor_the_slots(est):
    seq = students(T=8)
    base = stream_arrays(est, seq, True)
    # ids moved by an increasing map: the same estimate
    ids = seq.track_ids * 7 + 1000
    moved = stream_arrays(est, replace(seq, track_ids=ids), True)
    for k in ("camera", "positions", "positions_cov"):
        np.testing.assert_array_equal(moved[k], base[k])
    # more internal slots (tracks given slots that never appear): the same estimate
    o = OnlineEstimator(seq.intrinsics, seq.image_size, seq.camera_height,
                        seq.pedestrian_height, estimator=est)
    for k in range(40):
        o._core.slot(900_000 + k)
    for i in range(seq.T):
        e = o.update(frame_boxes(seq, i), 0.4 * i)
        np.testing.assert_array_equal(e.camera, base["camera"][i])


def test_new_ids_appear_old_ones_vanish_and_come_back(est):
    seq = students(T=12, permute=False)
    obs = seq.observed
    n = int(np.flatnonzero(obs[[0, 1, 9, 10, 11]].all(0))[0])
    tid = int(seq.track_ids[n])
    o = OnlineEstimator(seq.intrinsics, seq.image_size, seq.camera_height,
                        seq.pedestrian_height, estimator=est)
    seen, ids = [], set()
    for i in range(seq.T):
        b = frame_boxes(seq, i)
        if 2 <= i < 9:  # the track vanishes for longer than the network keeps it, then returns
            b.pop(tid)
        e = o.update(b, 0.4 * i)
        seen.append(tid in e.positions)
        assert set(e.positions) >= set(b) and all(np.isfinite(p).all()
                                                  for p in e.positions.values())
        ids |= set(b)
    assert seen[0] and seen[-1] and not seen[8]
    assert len(o._ids) == len(ids)  # one slot per id, also for the one that came back


def test_a_refused_update_leaves_the_next_good_one_unaffected(est):
    seq = mot25(T=31, odometry=True)
    ref = stream_arrays(est, seq, True)
    o = OnlineEstimator(seq.intrinsics, seq.image_size, seq.camera_height,
                        seq.pedestrian_height, estimator=est, wheel_odometry=True)
    sig = seq.odometry_sigma
    for i in range(seq.T):
        boxes = frame_boxes(seq, i)
        stamp = i * float(seq.dt)
        odo = None if i == 0 else (seq.odometry[i - 1], sig)
        tid = next(iter(boxes))
        good = boxes[tid]
        bad_calls = [
            ({**boxes, tid: [good[2], good[1], good[0], good[3]]}, stamp, odo, f"track {tid}"),
            ({**boxes, tid: [good[0], np.nan, good[2], good[3]]}, stamp, odo, f"track {tid}"),
            ({**boxes, tid: [good[0], np.inf, good[2], good[3]]}, stamp, odo, f"track {tid}"),
            ({**boxes, tid: ["a", 1, 2, 3]}, stamp, odo, f"track {tid}"),
            ({**boxes, tid: [1.0, 2.0, 3.0]}, stamp, odo, f"track {tid}"),
            ({**boxes, 4.5: good}, stamp, odo, "track id 4.5"),
            (list(boxes.values()), stamp, odo, "boxes must map"),
            (boxes, stamp, ([0.1, 0.0, np.inf], sig), "odometry"),
            (boxes, stamp, ([0.1, 0.0, 0.0], [0.1, 0.0, 0.1]), "sigma"),
            (boxes, float("nan"), odo, "timestamp"),
        ]
        if i > 0:  # a timestamp that goes back, or repeats
            bad_calls += [(boxes, stamp - 0.5 * float(seq.dt) - 1.0, odo, "not after"),
                          (boxes, (i - 1) * float(seq.dt), odo, "not after")]
        for b, s, od, msg in bad_calls if i % 4 in (0, 1) else bad_calls[:1]:
            with pytest.raises(ValueError, match=msg):
                o.update(b, s, od)
        e = o.update(boxes, stamp, odo)
        np.testing.assert_array_equal(e.camera, ref["camera"][i])
        assert e.keyframe == ref["keyframe"][i]
        for t, p in e.positions.items():
            n = int(np.flatnonzero(seq.track_ids == t)[0])
            np.testing.assert_array_equal(p, ref["positions"][i, n])


def test_refusals_are_stream_input_errors_naming_the_argument(est):
    K = camera_intrinsics(369.5, 369.5, 640, 360)
    with pytest.raises(StreamInputError, match="camera_height"):
        OnlineEstimator(K, (1280, 720), 1e4, estimator=est)
    with pytest.raises(ValueError, match="intrinsics"):
        OnlineEstimator(np.eye(2), (1280, 720), 1.6, estimator=est)
    with pytest.raises(ValueError, match="either"):
        OnlineEstimator(K, (1280, 720), 1.6, estimator=est, window=5)
    o = OnlineEstimator(K, (1280, 720), 1.6, estimator=est)
    with pytest.raises(StreamInputError, match="track 7: box .* u_max <= u_min"):
        o.update({7: [600, 400, 590, 500]}, 0.0)
    assert o._clock.last is None and o._core.t == 0


def test_unusable_boxes_are_dropped_and_named(est):
    K = camera_intrinsics(369.5, 369.5, 640, 360)
    o = OnlineEstimator(K, (1280, 720), 1.6, estimator=est)
    e = o.update({1: [600, 330, 640, 450], 2: [600, 100, 640, 200], 3: [-90, 400, -10, 500]},
                 0.0)
    assert e.dropped == (2, 3) and set(e.positions) == {1}
    assert np.allclose(e.camera, 0) and e.keyframe


def test_frames_between_steps_are_propagated_and_reset_starts_over(est):
    seq = mot25(T=31, odometry=False)
    o = OnlineEstimator(seq.intrinsics, seq.image_size, seq.camera_height,
                        seq.pedestrian_height, estimator=est)
    es = [o.update(frame_boxes(seq, i), i / 25) for i in range(seq.T)]
    assert [i for i, e in enumerate(es) if e.keyframe] == [0, 10, 20, 30]
    assert es[0].camera.tolist() == [0.0, 0.0, 0.0]  # the origin exactly, as a file's result
    assert [e.step for e in es[:12]] == [0] * 10 + [1, 1]
    np.testing.assert_array_equal(es[5].camera, es[0].camera)  # one keyframe: held
    # past keyframe 1 the camera goes on at the step 0 -> 1's velocity
    from hybrid_vb import geometry as geo

    np.testing.assert_allclose(es[15].camera, geo.pose_interpolate(es[0].camera, es[10].camera,
                                                                   1.5))
    np.testing.assert_array_equal(es[15].camera_cov, es[10].camera_cov)
    o.reset()
    again = [o.update(frame_boxes(seq, i), 100 + i / 25) for i in range(11)]
    for a, b in zip(again, es[:11]):
        np.testing.assert_array_equal(a.camera, b.camera)


def test_odometry_between_keyframes_is_composed_as_the_file_does():
    rng = np.random.default_rng(1)
    odo = rng.normal(0, 0.1, (10, 3))
    s = np.array([0.01, 0.02, 0.003])
    r, sigma = _compose([(o, s) for o in odo])
    np.testing.assert_array_equal(r, compose_odometry(odo, np.array([0, 10]))[0])
    np.testing.assert_array_equal(sigma, s * np.sqrt(np.diff([0, 10]).mean()))
    yaw = odo.copy()
    yaw[:, :2] = np.nan
    r, _ = _compose([(o, s) for o in yaw])
    assert np.isnan(r[:2]).all() and np.isclose(r[2], odo[:, 2].sum())
    r, _ = _compose([(odo[0], s), None, (odo[2], s)])
    assert np.isnan(r).all()
    assert _compose([None, None]) is None
    one = _compose([(odo[3], s)])
    assert one[0] is not odo[3] and np.array_equal(one[0], odo[3]) and np.array_equal(one[1], s)


@pytest.mark.parametrize("fps", [2.5, 5, 10, 24, 25, 29.97, 30, 50, 60, 120])
def test_the_stream_clock_picks_the_files_keyframes(fps):
    dt = 0.4 if fps == 2.5 else 1 / fps
    T = int(round(12 * fps)) + 1
    c = KeyframeClock()
    keys = []
    for i in range(T):
        tick = c.decide(i * dt)
        c.commit(i * dt, tick)
        if tick.keyframe:
            keys.append(i)
    np.testing.assert_array_equal(keys, plan_keyframes(dt, T).index)


def test_the_stream_clock_survives_jitter_and_dropped_frames():
    c = KeyframeClock()
    picks = []
    for s in (0.0, 0.385, 0.79, 1.17, 1.186, 1.203, 1.5, 1.65):
        tick = c.decide(s)
        c.commit(s, tick)
        picks.append((tick.keyframe, tick.step, tick.late))
    # 0.385 and 0.79 lie within 0.02 s of their steps (0.4, 0.8); 1.17 is 0.03 s early for
    # 1.2, but 0.38 s after the last frame, whose spacing puts the next at 1.55: it is taken
    # (rule 2); 1.186, 1.203 and 1.5 (0.1 s early) are no keyframe of the step at 1.6, whose
    # frame is missing; 1.65 is late (0.05 s): taken, and the due times stay; 2.2 is 0.2 s
    # late for 2.0: taken, and the clock starts again from it
    for s in (2.2,):
        tick = c.decide(s)
        c.commit(s, tick)
        picks.append((tick.keyframe, tick.step, tick.late))
    assert picks == [(True, 0, False), (True, 1, False), (True, 2, False), (True, 3, False),
                     (False, 4, False), (False, 4, False), (False, 4, False), (True, 4, True),
                     (True, 5, True)]
    assert c.due(6) == pytest.approx(2.6)
    # a dense stream never takes a frame early: 1.14 and 1.17 (after 1.1) wait for 1.203
    d = KeyframeClock()
    keys = []
    for s in (0.0, 0.4, 0.8, 1.1, 1.14, 1.17, 1.203):
        tick = d.decide(s)
        d.commit(s, tick)
        keys.append(tick.keyframe)
    assert keys == [True, True, True, False, False, False, True] and d.next_step == 4


def test_a_dropped_keyframe_frame_keeps_the_due_times():
    """update()'s docstring's example: at 25 fps without frame 10 the keyframe of step 1 is
    0.44 s (0.04 s late: within 0.08 s, the clock keeps its due times), and step 2's 0.8 s."""
    c = KeyframeClock()
    keys = []
    for i in [*range(10), *range(11, 31)]:
        tick = c.decide(i / 25)
        c.commit(i / 25, tick)
        if tick.keyframe:
            keys.append(round(i / 25, 6))
    assert keys == [0.0, 0.44, 0.8, 1.2]
    assert "at 25 fps without frame 10 the keyframes are 0.44 s, then 0.8 s" in " ".join(
        OnlineEstimator.update.__doc__.split())


def test_a_sparse_stream_with_jitter_loses_no_step():
    """2.5 Hz with up to 50 ms of jitter (seeded): every frame is its step's keyframe, none
    late, the due times stay on the first frame's grid; a frame exactly 0.02 s early (1.18
    against 3 * 0.4 in floating point) is within the tolerance."""
    rng = np.random.default_rng(3)
    stamps = 0.4 * np.arange(16) + np.r_[0.0, rng.uniform(-0.05, 0.05, 15)]
    c = KeyframeClock()
    ticks = []
    for s in stamps:
        ticks.append(c.decide(float(s)))
        c.commit(float(s), ticks[-1])
    assert [(t.keyframe, t.step) for t in ticks] == [(True, k) for k in range(16)]
    assert min(t.offset for t in ticks) < -0.02  # some came past the tolerance early
    assert max(t.offset for t in ticks) > 0.02  # and some late
    assert c.due(16) == pytest.approx(6.4)
    e = KeyframeClock()
    for s in (0.0, 0.4, 0.8, 1.18):
        tick = e.decide(s)
        e.commit(s, tick)
    assert tick.keyframe and tick.step == 3 and abs(tick.offset + 0.02) < 1e-12


def test_importing_the_package_stays_cheap():
    code = ("import sys, hybrid_vb\n"
            "assert 'torch' not in sys.modules and 'gtsam' not in sys.modules\n"
            "assert hybrid_vb.OnlineEstimator.__name__ == 'OnlineEstimator'\n"
            "assert hybrid_vb.FrameEstimate and 'torch' not in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_the_streaming_example_runs():
    p = subprocess.run([sys.executable, str(EXAMPLES / "stream.py"), "--frames", "40"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert lines[0].split()[:4] == ["frame", "x", "y", "yaw"] and len(lines) == 41
    rows = [ln.split() for ln in lines[1:]]
    assert [r[0] for r in rows[:3]] == ["1", "2", "3"]
    assert [r[-1] for r in rows].count("yes") == 4  # frames 1, 11, 21, 31
    assert all(np.isfinite([float(v) for v in r[1:4]]).all() for r in rows)


def test_the_streaming_example_says_where_a_bad_box_is(tmp_path):
    """A box the library refuses (width -5) is named with its frame and the lines of its
    rows, not the library's message alone."""
    bad = tmp_path / "bad.txt"
    bad.write_text("1,1,600,400,40,100\n2,1,600,400,40,100\n2,2,1,10,-5,5\n"
                   "2,3,700,400,40,100\n")
    p = subprocess.run([sys.executable, str(EXAMPLES / "stream.py"), str(bad)],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 2
    assert p.stderr.splitlines() == [f"error: {bad}: frame 2 (lines 2-4): track 2: box [1.0, "
                                     "10.0, -4.0, 15.0] has u_max <= u_min or v_max <= v_min"]


def test_fallbacks_on_a_failing_frame_are_the_files_too(est, tmp_path, monkeypatch):
    """A smoother failure (refine on) and a network failure (refine off) on frame 3: the
    stream flags and bridges them exactly as the file path does."""
    from hybrid_vb.model import rollout
    from hybrid_vb.smoother import WindowSmoother

    real_opt, real_pred = WindowSmoother.optimize, rollout.Engine.predict

    def flaky_opt(self):
        if max(self.tracks) == 3:
            raise ZeroDivisionError("a bug deep inside")
        return real_opt(self)

    def flaky_pred(self, t, state):
        if t == 3:
            raise RuntimeError("cholesky: the factorization could not be completed")
        return real_pred(self, t, state)

    monkeypatch.setattr(WindowSmoother, "optimize", flaky_opt)
    seq = students(T=8)
    src = save_sequence(seq, tmp_path / "s.npz")
    assert smooth_main([str(src), "--out", str(tmp_path / "r.npz"), "--quiet",
                        "--estimate", "online"]) == 0
    res = load_result(tmp_path / "r.npz")
    s = stream_arrays(est, seq, True)
    assert s["refine_failed"][3] and res.extras["refine_failed"][3]
    assert np.array_equal(s["refine_failed"], res.extras["refine_failed"])
    for k in ("camera", "positions", "positions_cov"):
        assert_same(s[k], getattr(res, k), k)
    # the network alone: a failed network step holds the last estimate
    monkeypatch.setattr(rollout.Engine, "predict", flaky_pred)
    o = OnlineEstimator(seq.intrinsics, seq.image_size, seq.camera_height,
                        seq.pedestrian_height, refine=False, estimator=est)
    es = [o.update(frame_boxes(seq, i), 0.4 * i) for i in range(seq.T)]
    assert es[3].refine_failed and not es[4].refine_failed
    np.testing.assert_array_equal(es[3].camera, es[2].camera)
    assert np.isfinite(es[-1].camera).all()


def test_a_rate_that_misses_the_steps_warns_once_a_dropped_frame_does_not(est):
    """At 7 fps every keyframe comes 0.029 s late (past the 0.02 s tolerance: a file at that
    rate is refused): after three in a row the stream says so once (StreamRateWarning, naming
    the share the steps are too long). 25 and 30 fps, a dropped keyframe frame at 25 fps, and
    10 Hz say nothing."""
    import warnings

    from hybrid_vb import StreamGapWarning, StreamRateWarning

    seq = mot25(T=71, odometry=False)

    def run(fps, n=40, skip=()):
        o = OnlineEstimator(seq.intrinsics, seq.image_size, seq.camera_height,
                            seq.pedestrian_height, refine=False, estimator=est)
        with warnings.catch_warnings(record=True) as got:
            warnings.simplefilter("always")
            for i in range(n):
                if i not in skip:
                    o.update(frame_boxes(seq, i), i / fps)
        return [w for w in got if issubclass(w.category, (StreamRateWarning,
                                                          StreamGapWarning))]

    slow = run(7)
    assert len(slow) == 1 and slow[0].category is StreamRateWarning
    assert "keyframes at 0.428571, 0.857143, 1.28571 s" in str(slow[0].message)
    assert "came 0.029-0.086 s late" in str(slow[0].message)
    assert "7 % long" in str(slow[0].message)
    assert run(25) == [] and run(30) == [] and run(10) == []
    assert run(25, skip={10}) == []  # one late keyframe (0.04 s): a dropped frame, no rate


def test_a_long_stop_suggests_reset(est):
    from hybrid_vb import StreamGapWarning

    seq = mot25(T=71, odometry=False)
    o = OnlineEstimator(seq.intrinsics, seq.image_size, seq.camera_height,
                        seq.pedestrian_height, refine=False, estimator=est)
    for i in range(3):
        o.update(frame_boxes(seq, 10 * i), 0.4 * i)
    with pytest.warns(StreamGapWarning) as got:
        o.update(frame_boxes(seq, 30), 2.0)  # 1.2 s late: a gap, no more
        o.update(frame_boxes(seq, 40), 100.0)  # 97.6 s: another scene, maybe
    said = [str(w.message) for w in got]
    assert len(said) == 2 and "reset()" not in said[0]
    assert said[1].endswith("the estimate may jump; after a stop this long, reset() starts "
                            "afresh (timestamps are in seconds: stamps in milliseconds make "
                            "every step a gap)")


def test_an_uncalibrated_checkpoint_is_warned_of_as_smooth_does(tmp_path, capsys):
    import warnings

    ck = Path(__file__).resolve().parents[1] / "hybrid_vb" / "checkpoints" / "vb_c_eth_noisy.pt"
    with pytest.warns(UserWarning, match=r"vb_c_eth_noisy.pt carries no smoother calibration"):
        OnlineEstimator(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), (640, 480), 1.5,
                        checkpoint=ck)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # refine off, or the shipped (calibrated) model: silent
        OnlineEstimator(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), (640, 480), 1.5,
                        checkpoint=ck, refine=False)
        OnlineEstimator(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), (640, 480), 1.5)
    ex = Path(__file__).resolve().parents[1] / "examples" / "hotel_ideal.npz"
    assert smooth_main([str(ex), "--checkpoint", str(ck), "--quiet", "--estimate", "online",
                        "--out", str(tmp_path / "r.npz")]) == 0
    assert "vb_c_eth_noisy.pt carries no smoother calibration" in capsys.readouterr().err


def test_the_memory_per_id_is_one_measured_figure_everywhere():
    """stream.py, track_slots.py and README state the same figure and its command."""
    from hybrid_vb import stream, track_slots

    readme = (ROOT / "README.md").read_text()
    for text in (stream.__doc__, track_slots.__doc__, readme):
        flat = " ".join(text.split())
        assert "about 3.5 kB" in flat and "3.49 kB" in flat
        assert "scripts/stream_memory.py --keyframes 600" in flat


def test_the_package_lists_its_public_names_only():
    import hybrid_vb

    assert dir(hybrid_vb) == sorted(hybrid_vb.__all__)  # no 'annotations', no 'importlib'
    assert all(getattr(hybrid_vb, name) is not None for name in hybrid_vb.__all__)


def test_the_file_api_is_importable_from_the_package():
    import subprocess
    import sys

    import hybrid_vb
    from hybrid_vb import animate, estimator, plots, sequence

    assert hybrid_vb.Estimator is estimator.Estimator
    assert hybrid_vb.load_sequence is sequence.load_sequence
    assert hybrid_vb.save_result is sequence.save_result
    assert hybrid_vb.Result is sequence.Result
    assert hybrid_vb.plot_result is plots.plot_result
    assert hybrid_vb.animate_result is animate.animate_result
    # importing the package stays cheap: neither torch nor gtsam until a name is used
    code = ("import sys, hybrid_vb; print('torch' in sys.modules, 'gtsam' in sys.modules); "
            "hybrid_vb.load_sequence; print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "False", "False"]
