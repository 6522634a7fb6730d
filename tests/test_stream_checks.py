"""The streaming API's checks beyond a malformed argument (hybrid_vb.stream_checks): an
implausible odometry reading is not used and named, wheel_odometry=True without a full
reading is warned of, a calibration that drops every box is warned of, a principal point
outside the image is warned of, the constructor refuses non-numbers, an estimator cannot be
pickled or copied, the gap warning says the stamps are seconds."""

from __future__ import annotations

import copy
import pickle
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb import (
    OnlineEstimator,
    StreamCameraWarning,
    StreamCopyError,
    StreamGapWarning,
    StreamInputError,
    StreamOdometryWarning,
)
from hybrid_vb.data.mot import camera_intrinsics
from hybrid_vb.feed import frame_boxes
from hybrid_vb.sequence import load_sequence
from hybrid_vb.smooth import Estimator
from hybrid_vb.stream_checks import (
    MAX_ODOMETRY_SPEED,
    NO_FULL_READING_STEPS,
    UNUSABLE_KEYFRAMES,
    gate_file_odometry,
    gate_reading,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
K = camera_intrinsics(369.5, 369.5, 640, 360)
GOOD = {1: [600.0, 400.0, 640.0, 500.0]}  # feet below the horizon row 360: usable
BAD = {1: [600.0, 100.0, 640.0, 200.0], 2: [700.0, 150.0, 730.0, 210.0]}  # above it


@pytest.fixture(scope="module")
def est():
    return Estimator()


@pytest.fixture(scope="module")
def wheel():
    return load_sequence(EXAMPLES / "students_wheel.npz").first_frames(14)


def feed(est, seq, odometry, refine=True, wheel_odometry=True, intrinsics=None):
    """The estimates of ``seq`` fed frame by frame (as feed.run_file) with ``odometry`` rows,
    and the warnings of the library's odometry and camera classes."""
    o = OnlineEstimator(seq.intrinsics if intrinsics is None else intrinsics, seq.image_size,
                        seq.camera_height, seq.pedestrian_height, refine=refine, estimator=est,
                        wheel_odometry=wheel_odometry)
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        out = [o.update(frame_boxes(seq, i), i * float(seq.dt),
                        None if odometry is None or i == 0 else (odometry[i - 1],
                                                                 seq.odometry_sigma))
               for i in range(seq.T)]
    said = [w for w in got if issubclass(w.category, (StreamOdometryWarning,
                                                       StreamCameraWarning))]
    return out, said


def same(a, b) -> bool:
    """Two runs' estimates equal bit for bit."""
    for x, y in zip(a, b, strict=True):
        if not (np.array_equal(x.camera, y.camera) and np.array_equal(x.camera_cov,
                                                                        y.camera_cov)
                and x.positions.keys() == y.positions.keys()
                and all(np.array_equal(x.positions[i], y.positions[i])
                        and np.array_equal(x.positions_cov[i], y.positions_cov[i])
                        for i in x.positions)):
            return False
    return True


def test_an_implausible_odometry_reading_is_not_used_and_named(est, wheel):
    base, said = feed(est, wheel, wheel.odometry)
    assert said == []  # the shipped readings are all plausible
    jump, nan, small = (wheel.odometry.copy() for _ in range(3))
    jump[10, 0] += 50.0  # 50 m in 0.4 s: the reading of frame 11, at 4.4 s
    nan[10] = np.nan
    small[10, 0] += 1.0  # 2.5 m/s more: plausible, used
    got, said = feed(est, wheel, jump)
    assert len(said) == 1 and said[0].category is StreamOdometryWarning
    msg = str(said[0].message)
    assert msg.startswith(f"frame at 4.4 s: odometry reading [{jump[10, 0]:.6g}, ")
    assert f"MAX_ODOMETRY_SPEED {MAX_ODOMETRY_SPEED:g} m/s" in msg and "not used" in msg
    ref, said_nan = feed(est, wheel, nan)
    assert said_nan == [] and same(got, ref)  # the jump is as no reading, bit for bit
    assert not same(got, base)
    used, said_small = feed(est, wheel, small)
    assert said_small == [] and not same(used, ref) and not same(used, base)
    assert abs(used[11].camera[0] - base[11].camera[0]) < 1.5  # no 50 m


def test_the_gate_reads_each_reading_over_its_own_frame_spacing():
    sigma = np.array([0.01, 0.01, 0.004])
    # at 25 fps a reading is one frame's motion: 0.3 m in 0.04 s is 7.5 m/s, 0.5 m 12.5 m/s
    ok = (np.array([0.3, 0.0, 0.0]), sigma)
    assert gate_reading(ok, 1.04, 1.0) == (ok, [])
    for r in ([0.5, 0.0, 0.0], [0.0, 0.0, 0.5], [np.nan, np.nan, 0.5]):  # also a gyro's yaw
        (reading, s), notes = gate_reading((np.array(r), sigma), 1.04, 1.0)
        assert np.isnan(reading).all() and s is sigma and len(notes) == 1
        assert notes[0][0] is StreamOdometryWarning and "frame at 1.04 s" in notes[0][1]
    assert "rad/s" in notes[0][1] and "m/s" not in notes[0][1]
    assert gate_reading((np.array([50.0, 0, 0]), sigma), 0.0, None)[1] == []  # 1st: ignored
    # a yaw given unwrapped is the turn it is: 2 pi - 0.01 over 0.04 s is -0.25 rad/s
    turn = (np.array([0.0, 0.0, 2 * np.pi - 0.01]), sigma)
    assert gate_reading(turn, 1.04, 1.0) == (turn, [])


def test_a_files_implausible_row_is_not_used_and_named(est, wheel):
    assert gate_file_odometry(wheel, "w.npz") is wheel  # plausible rows: the file as it is
    jump, nan = wheel.odometry.copy(), wheel.odometry.copy()
    jump[10, 0] += 50.0
    nan[10] = np.nan
    with pytest.warns(StreamOdometryWarning, match=r"^w\.npz: key 'odometry': step 10 \(frame "
                      r"10 -> 11\): odometry reading \[50\.\d+, .*not used") as got:
        res = est.run(replace(wheel, odometry=jump), "rollout", True, where="w.npz")[0]
    assert len([w for w in got if w.category is StreamOdometryWarning]) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", StreamOdometryWarning)
        ref = est.run(replace(wheel, odometry=nan), "rollout", True, where="w.npz")[0]
    for k in ("camera", "positions", "camera_cov", "positions_cov", "raw_camera",
              "raw_positions", "odometry_camera"):
        a = getattr(res, k) if hasattr(res, k) else res.extras[k]
        b = getattr(ref, k) if hasattr(ref, k) else ref.extras[k]
        assert np.array_equal(a, b, equal_nan=True), k
    two = jump.copy()
    two[3, 1] = 9.0
    with pytest.warns(StreamOdometryWarning, match=r"2 rows not used, the first: step 3 "):
        gate_file_odometry(replace(wheel, odometry=two), "w.npz")


def test_wheel_odometry_without_a_full_reading_is_warned_of_once(est, wheel):
    gyro = wheel.odometry.copy()
    gyro[:, :2] = np.nan
    for odometry in (None, gyro):
        _, said = feed(est, wheel, odometry, refine=False)
        assert len(said) == 1 and said[0].category is StreamOdometryWarning
        msg = str(said[0].message)
        assert (f"first {NO_FULL_READING_STEPS} keyframe steps (to 2 s" in msg
                and "covariances assume full readings" in msg
                and "wheel_odometry=False" in msg)
    assert feed(est, wheel, wheel.odometry, refine=False)[1] == []
    assert feed(est, wheel, None, refine=False, wheel_odometry=False)[1] == []
    late = gyro.copy()
    late[3] = wheel.odometry[3]  # one full reading, at step 4: enough
    assert feed(est, wheel, late, refine=False)[1] == []


def test_a_calibration_that_drops_every_box_is_warned_of(est, wheel):
    Kb = wheel.intrinsics.copy()
    Kb[0, 2], Kb[1, 2] = wheel.intrinsics[1, 2], wheel.intrinsics[0, 2]  # cx, cy swapped
    out, said = feed(est, wheel, None, refine=False, wheel_odometry=False, intrinsics=Kb)
    assert len(said) == 1 and said[0].category is StreamCameraWarning
    msg = str(said[0].message)
    assert "every one was dropped as unusable" in msg and "cx=360, cy=640" in msg
    assert "image_size (1280, 720)" in msg and "camera_height (1.6 m)" in msg
    assert all(e.dropped for e in out[2:])
    assert feed(est, wheel, None, refine=False, wheel_odometry=False)[1] == []


def test_the_dropped_boxes_warning_counts_keyframes_in_a_row_and_rearms():
    o = OnlineEstimator(K, (1280, 720), 1.6, refine=False)
    frames = [BAD, {}, BAD, GOOD, BAD, BAD, BAD, BAD, BAD, GOOD, BAD, BAD, BAD]
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        for i, boxes in enumerate(frames):
            o.update(boxes, 0.4 * i)
    said = [str(w.message) for w in got if w.category is StreamCameraWarning]
    assert UNUSABLE_KEYFRAMES == 3 and len(said) == 2  # frames 4-6, then 10-12: once a run
    assert said[0].startswith("the keyframes at 1.6, 2, 2.4 s had 6 boxes and every one")
    assert said[1].startswith("the keyframes at 4, 4.4, 4.8 s had 6 boxes")


def test_a_principal_point_outside_the_image_is_warned_of(est, wheel):
    Kc = K.copy()
    Kc[1, 2] = 2000.0
    with pytest.warns(StreamCameraWarning, match=r"^intrinsics: principal point cx=640, "
                      r"cy=2000 px lies outside the 1280 x 720 image"):
        OnlineEstimator(Kc, (1280, 720), 1.6, estimator=est)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        OnlineEstimator(K, (1280, 720), 1.6, estimator=est)  # inside: silent
        # a file with it is valid (sequence.py, inputs.check_camera): its feed stays silent
        OnlineEstimator._for_file(est, replace(wheel, intrinsics=Kc), False, "off", False)


@pytest.mark.parametrize("kw, words", [
    (dict(image_size=(1280.5, 720)), r"^image_size must be whole numbers of pixels, got "
                                     r"\[1280\.5, 720\.0\]$"),
    (dict(image_size=("1280", "720")), r"^image_size must be \(width, height\)"),
    (dict(camera_height="1.6"), r"^camera_height must be a number of metres, got '1\.6'$"),
    (dict(camera_height=[1.6]), r"^camera_height must be one number of metres"),
    (dict(pedestrian_height="1.7"), r"^pedestrian_height must be a number of metres"),
    (dict(pedestrian_height=True), r"^pedestrian_height must be a number of metres"),
    (dict(intrinsics=K.astype(str)), r"^intrinsics must be a \(3, 3\) pinhole matrix of "
                                     r"numbers"),
])
def test_the_constructor_refuses_what_is_not_a_number(est, kw, words):
    args = dict(intrinsics=K, image_size=(1280, 720), camera_height=1.6, estimator=est) | kw
    with pytest.raises(StreamInputError, match=words):
        OnlineEstimator(**args)


def test_the_constructor_takes_numpy_numbers_and_whole_floats(est):
    o = OnlineEstimator(K, np.array([1280.0, 720.0]), np.float32(1.6),
                        pedestrian_height=np.float64(1.7), estimator=est)
    assert o.camera.image_size.tolist() == [1280, 720] and o.camera.camera_height == \
        pytest.approx(1.6)


def test_an_estimator_cannot_be_pickled_or_copied(est):
    o = OnlineEstimator(K, (1280, 720), 1.6, refine=False, estimator=est)
    o.update(GOOD, 0.0)
    for how in (pickle.dumps, copy.deepcopy, copy.copy):
        with pytest.raises(StreamCopyError, match=r"^an OnlineEstimator cannot be pickled or "
                           r"copied \(its GTSAM graph holds Python callbacks\); to start over "
                           r"call reset\(\), or build a new estimator") as got:
            how(o)
        assert isinstance(got.value, TypeError) and "\n" not in str(got.value)
    assert o.update(GOOD, 0.4).keyframe  # still the same estimator, going on


def test_the_gap_warning_says_stamps_are_seconds(est):
    o = OnlineEstimator(K, (1280, 720), 1.6, refine=False, estimator=est)
    o.update(GOOD, 0)
    with pytest.warns(StreamGapWarning, match=r"frame at 40 s comes 39\.60 s .*\(timestamps "
                      r"are in seconds: stamps in milliseconds make every step a gap\)$"):
        o.update(GOOD, 40)  # 40 ms meant


def test_smooth_prints_a_files_implausible_row_as_one_warning_line(wheel, tmp_path, capsys):
    """Through ``smooth`` the row's warning is one ``warning:`` line, as the command's own
    (not Python's two-line format with the source line), and Python's format is back after."""
    from hybrid_vb.sequence import save_sequence
    from hybrid_vb.smooth import main

    jump = wheel.odometry.copy()
    jump[10, 0] += 50.0
    save_sequence(replace(wheel, odometry=jump), tmp_path / "jump.npz")
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-m", "hybrid_vb.smooth", str(tmp_path / "jump.npz"),
                          "--out", str(tmp_path / "res")], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr
    err = run.stderr.splitlines()
    hits = [i for i, line in enumerate(err) if "key 'odometry'" in line]
    assert len(hits) == 1 and err[hits[0]].startswith("warning: ")
    assert "not used" in err[hits[0]] and "warnings.warn" not in run.stderr
    before = warnings.formatwarning  # in-process: Python's format is back after main
    assert main([str(tmp_path / "nothing.npz")]) == 2
    capsys.readouterr()
    assert warnings.formatwarning is before


def test_a_warning_raised_as_an_error_leaves_a_complete_update(est, wheel):
    """With the warnings made errors, the frames that warn (a gap at frame 5, wheel_odometry
    with no full reading by frame 7, an implausible reading at frame 10) raise from a complete
    update: every later estimate, and the state at the end, are those of a run that ignores
    them (before, the clock moved on and the network did not: a step was lost)."""
    sigma = wheel.odometry_sigma

    def run(action):
        o = OnlineEstimator(wheel.intrinsics, wheel.image_size, wheel.camera_height,
                            wheel.pedestrian_height, refine=True, estimator=est,
                            wheel_odometry=True)
        out, raised = {}, []
        with warnings.catch_warnings():
            warnings.simplefilter(action)
            for i in (0, 1, 2, *range(5, wheel.T)):  # frames 3 and 4 missing: a gap
                reading = wheel.odometry[i - 1] + (50.0 if i == 10 else 0.0)
                try:
                    out[i] = o.update(frame_boxes(wheel, i), 0.4 * i,
                                      (reading, sigma) if i >= 8 else None)
                except (StreamGapWarning, StreamOdometryWarning) as w:
                    raised.append((i, type(w)))
        return o, out, raised

    calm, want, _ = run("ignore")
    strict, got, raised = run("error")
    assert raised == [(5, StreamGapWarning), (7, StreamOdometryWarning),
                      (10, StreamOdometryWarning)]
    assert same([want[i] for i in got], list(got.values()))
    assert (strict._core.t, strict._clock.next_step, strict._clock.last) == \
        (calm._core.t, calm._clock.next_step, calm._clock.last) == (12, 12, 5.2)
    with pytest.raises(StreamInputError, match="not after"):  # frame 13 was taken
        strict.update(frame_boxes(wheel, 13), 5.2)


@pytest.mark.parametrize("kw, words", [
    (dict(refine=None), r"^refine must be True or False, got None$"),
    (dict(refine="no"), r"^refine must be True or False, got 'no'$"),
    (dict(refine=np.array([1, 0])), r"^refine must be True or False, got array"),
    (dict(wheel_odometry="no"), r"^wheel_odometry must be True or False, got 'no'$"),
    (dict(wheel_odometry=1), r"^wheel_odometry must be True or False, got 1$"),
    (dict(checkpoint=5, estimator=None), r"^checkpoint must be a path \(str or pathlib\.Path\) "
                                         r"or None, got int$"),
    (dict(estimator="x"), r"^estimator must be a loaded hybrid_vb\.Estimator or None, got "
                          r"str$"),
])
def test_the_constructor_refuses_what_is_not_a_flag_a_path_or_an_estimator(est, kw, words):
    args = dict(intrinsics=K, image_size=(1280, 720), camera_height=1.6, estimator=est) | kw
    with pytest.raises(StreamInputError, match=words):
        OnlineEstimator(**args)
    o = OnlineEstimator(K, (1280, 720), 1.6, estimator=est, refine=np.bool_(False),
                        wheel_odometry=np.True_)  # numpy's bools are bools
    assert o.refine is False and o.wheel_odometry is True


def test_full_readings_without_wheel_odometry_are_warned_of_once(est, wheel):
    """wheel_odometry=False with full [dx, dy, dyaw] readings: the smoother does not lean on
    them as the file path (which decides from its readings) does; said once, again after
    reset; a gyroscope's yaw alone says nothing, nor does a file's feed."""
    _, said = feed(est, wheel, wheel.odometry, refine=False, wheel_odometry=False)
    assert len(said) == 1 and said[0].category is StreamOdometryWarning
    assert str(said[0].message).startswith("wheel_odometry=False, but the step to 0.4 s has "
                                           "a full [dx, dy, dyaw] odometry reading")
    assert "construct with wheel_odometry=True" in str(said[0].message)
    gyro = wheel.odometry.copy()
    gyro[:, :2] = np.nan
    assert feed(est, wheel, gyro, refine=False, wheel_odometry=False)[1] == []
    for o in (OnlineEstimator(K, (1280, 720), 1.6, estimator=est, refine=False),
              OnlineEstimator._for_file(est, wheel, False, "off", False)):
        with warnings.catch_warnings(record=True) as got:
            warnings.simplefilter("always")
            for _ in range(2):
                for i in range(4):
                    o.update(GOOD, 0.4 * i, ([0.1, 0.0, 0.0], [0.01, 0.01, 0.01]))
                o.reset()
        n = len([w for w in got if w.category is StreamOdometryWarning])
        assert n == (0 if o._file else 2)  # once per estimator and reset; the file: none


def test_implausible_readings_are_warned_of_once_per_estimator(est):
    """Odometry in millimetres ([40, 0, 0] a frame at 25 fps: 1000 m/s) on every frame: the
    first reading is named, with word that the later ones go unsaid; once more after
    reset()."""
    o = OnlineEstimator(K, (1280, 720), 1.6, refine=False, estimator=est)
    mm = ([40.0, 0.0, 0.0], [0.01, 0.01, 0.004])
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        for _ in range(2):
            for i in range(50):
                o.update(GOOD, i / 25, mm)
            o.reset()
    said = [str(w.message) for w in got if w.category is StreamOdometryWarning]
    assert len(said) == 2 and said[0] == said[1]
    assert said[0].startswith("frame at 0.04 s: odometry reading [40, 0, 0] over 0.04 s "
                              "implies 1e+03 m/s")
    assert said[0].endswith("not used (taken as no reading); later implausible readings are "
                            "not used either, without a warning")


def _late_warnings(est, stamps):
    """``[(class, message)]`` of the gap and rate warnings of a stream of ``GOOD`` frames."""
    from hybrid_vb import StreamRateWarning

    o = OnlineEstimator(K, (1280, 720), 1.6, refine=False, estimator=est)
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        for s in stamps:
            o.update(GOOD, s)
    return [(w.category, str(w.message)) for w in got
            if w.category in (StreamGapWarning, StreamRateWarning)]


def test_gaps_at_a_steady_spacing_are_one_rate_warning(est):
    """A 1 Hz stream (every keyframe 0.6 s late) and a 25 fps one stamped in milliseconds
    (every frame 39.6 s late): the first gap is said, the next ones at the same spacing are
    the one rate warning, not a gap a step (before: 29 and 99 gap warnings); the
    milliseconds note only for the frames 40 s apart."""
    from hybrid_vb import StreamRateWarning
    from hybrid_vb.stream import SECONDS_NOTE

    said = _late_warnings(est, [float(k) for k in range(30)])
    assert [c for c, _ in said] == [StreamGapWarning, StreamRateWarning]
    assert said[0][1] == ("frame at 1 s comes 0.60 s after its 0.4 s step was due (frames "
                          "missing?): the network takes the gap as one step, and the estimate "
                          "may jump")
    assert said[1][1].startswith("the frames miss the network's 0.4 s steps: the keyframes at "
                                 "1, 2, 3 s came about 0.600 s late (past the 0.02 s "
                                 "tolerance), their frames 1 s apart (1 Hz), so every step the "
                                 "network takes is 150 % long")
    assert SECONDS_NOTE not in said[1][1]
    ms = _late_warnings(est, [40.0 * k for k in range(100)])
    assert [c for c, _ in ms] == [StreamGapWarning, StreamRateWarning]
    assert all(m.endswith(SECONDS_NOTE) for _, m in ms) and "40 s apart" in ms[1][1]


def test_the_late_warnings_print_absurd_numbers_short(est):
    said = _late_warnings(est, [0.0, 0.4, 1e308])
    assert len(said) == 1 and said[0][1].startswith("frame at 1e+308 s comes 1e+308 s after")
    assert len(said[0][1]) < 300  # before: the offset in 309 digits


def test_the_rate_warning_tells_jitter_from_a_rate_that_misses_the_steps(est):
    """10 Hz with +-30 ms of jitter (seeded) keeps nearly every step, but some keyframes come
    past the tolerance: the one rate warning says the stamps jitter (their spacings) and asks
    for steadier stamps, not another rate; 7 fps (steady) is told its rate misses the steps."""
    from hybrid_vb import StreamRateWarning

    rng = np.random.default_rng(0)
    stamps = np.sort(np.arange(150) / 10 + rng.uniform(-0.03, 0.03, 150))
    stamps[0] = 0.0
    said = _late_warnings(est, [float(s) for s in stamps])
    assert [c for c, _ in said] == [StreamRateWarning]
    msg = said[0][1]
    assert "s apart: timestamps that jitter by more than the tolerance put keyframes off " \
           "their steps, so some steps the network takes are up to" in msg
    assert msg.endswith("stamp each frame when it is captured (not when it arrives), at a "
                        "steady 25 Hz or more or a multiple of 2.5 Hz")
    assert "every step" not in msg and "a file at this rate is refused" not in msg
    steady = _late_warnings(est, [k / 7 for k in range(40)])
    assert [c for c, _ in steady] == [StreamRateWarning]
    assert "their frames 0.143 s apart (7 Hz), so every step the network takes is 7 % long" \
        in steady[0][1]


@pytest.mark.parametrize("args, words", [
    (({}, "1.0"), r"^timestamp must be a number of seconds, got '1\.0'$"),
    (({}, True), r"^timestamp must be a number of seconds, got True$"),
    (({}, 10**400), r"^timestamp must be finite, got an integer past 1e308$"),
    (({1: ["600", "400", "640", "500"]}, 0.4),
     r"^track 1: box \['600', '400', '640', '500'\] is not 4 numbers$"),
    (({1: [True, 400.0, 640.0, 500.0]}, 0.4), r"^track 1: box \[True, .* is not 4 numbers$"),
    (({}, 0.4, ([0.1, 0.0, 0.0], [True] * 3)),
     r"^odometry: sigma must be 3 numbers, got \[True, True, True\]$"),
    (({}, 0.4, (["0.1", 0.0, 0.0], [0.1] * 3)), r"^odometry: reading must be 3 numbers"),
    (({np.uint64(2**63): GOOD[1]}, 0.4),
     r"^track id 9223372036854775808: ids must be signed 64-bit integers \(-2\*\*63 to "
     r"2\*\*63 - 1\)$"),
    (({}, 0.4, None, ("0.1", 0.0)), r"^attitude pitch must be a number of radians, got "
                                    r"'0\.1'$"),
])
def test_update_refuses_strings_and_bools_and_changes_nothing(est, args, words):
    """numpy would take "1.0" and True as numbers: refused in one line naming the argument or
    the track id, the estimator as it was."""
    o = OnlineEstimator(K, (1280, 720), 1.6, refine=False, estimator=est)
    o.update(GOOD, 0.0)
    with pytest.raises(StreamInputError, match=words):
        o.update(*args)
    assert o._clock.last == 0.0 and o._core.t == 1
    assert o.update(GOOD, np.array(0.4)).keyframe  # a 0-d array is a number


def test_intrinsics_not_of_the_pinhole_form_are_refused(est, wheel):
    """FORMAT.md's intrinsics are [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]: a skew or a last row
    other than 0 0 1 is refused in one line by the stream's constructor and, as the file's
    validator does, for a Sequence built in memory; the shipped examples pass."""
    from hybrid_vb.errors import FormatError

    skew, scaled = K.copy(), K.copy()
    skew[0, 1], scaled[2, 2] = 5.0, 2.0
    for bad in (skew, scaled):
        with pytest.raises(StreamInputError, match=r"^argument 'intrinsics': expected \[\[fx, "
                           r"0, cx\], \[0, fy, cy\], \[0, 0, 1\]\] \(zero skew, last row 0 0 "
                           r"1\), got \[\["):
            OnlineEstimator(bad, (1280, 720), 1.6, estimator=est)
    with pytest.raises(FormatError, match=r"^sequence: key 'intrinsics': expected .*zero skew"):
        est.run(replace(wheel, intrinsics=skew), "rollout", False)
    for path in sorted(EXAMPLES.glob("*.npz")):
        seq = load_sequence(path)
        OnlineEstimator(seq.intrinsics, seq.image_size, seq.camera_height,
                        seq.pedestrian_height, estimator=est)
