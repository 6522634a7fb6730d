"""The frame-rate rule (FORMAT.md: ``dt`` is honoured): keyframes, refusals, one result row per
input frame, and a 25 fps input against the 2.5 Hz run of the same trajectories."""

from pathlib import Path

import numpy as np
import pytest

from hybrid_vb import geometry as geo
from hybrid_vb.data.upsample import upsample_sequence
from hybrid_vb.errors import ConfigError
from hybrid_vb.framerate import Keyframes, expand_result, keyframe_sequence, plan_keyframes
from hybrid_vb.sequence import Result, load_result, load_sequence, save_sequence
from hybrid_vb.smooth import main as smooth_main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("dt, T, every", [(0.4, 7, 1), (0.04, 101, 10), (1 / 30, 121, 12),
                                          (0.2, 9, 2), (0.1, 13, 4), (1 / 24, 97, None)])
def test_keyframes_hit_every_step(dt, T, every):
    kf = plan_keyframes(dt, T)
    assert kf.index[0] == 0 and (np.diff(kf.index) > 0).all()
    times = kf.index * dt
    np.testing.assert_allclose(times, 0.4 * np.arange(kf.index.size), atol=0.02 + 1e-12)
    assert (T - 1 - kf.index[-1]) * dt < 0.4 + 0.02
    if every is not None:
        np.testing.assert_array_equal(kf.index, np.arange(0, T, every))
    assert kf.identity == (dt == 0.4) and kf.mask.sum() == kf.index.size


@pytest.mark.parametrize("dt, T, words", [(1.0, 10, "further apart than one"),
                                          (0.3, 10, "miss the network's steps"),
                                          (0.39, 30, "miss the network's steps"),
                                          (0.04, 5, "less than one network step")])
def test_rates_that_cannot_be_served_are_refused_in_one_line(dt, T, words):
    with pytest.raises(ConfigError) as e:
        plan_keyframes(dt, T, where="f.npz")
    msg = str(e.value)
    assert words in msg and "f.npz" in msg and "'dt'" in msg and "\n" not in msg


@pytest.mark.parametrize("hz", [2.5, 5, 7.5, 10, 12.5, 15, 17.5, 20, 22.5, 24, 25, 29.97, 60])
def test_the_rates_formats_md_lists_are_served(hz):
    plan_keyframes(1 / hz, int(60 * hz))  # a minute of frames


def test_ntsc_film_rate_is_refused_naming_24_hz():
    # 23.976 fps frames drift off the 0.4 s steps by up to 0.021 s (> 0.02): refused, and the
    # refusal names the served rate 0.1 % away; 7 fps has none that close
    with pytest.raises(ConfigError) as e:
        plan_keyframes(1001 / 24000, 1500, where="f.npz")
    msg = str(e.value)
    assert msg.endswith(". 24 Hz is served and 0.1 % off: read at it (import-mot --fps 24, or "
                        "dt 0.0416667), the video's clock runs 0.1 % fast, and so do the speeds")
    with pytest.raises(ConfigError) as e:
        plan_keyframes(1 / 7, 100, where="f.npz")
    assert "is served" not in str(e.value)


def test_ntsc_film_rate_is_refused_only_past_about_4_4_s():
    # FORMAT.md: 23.976 Hz frames drift 0.021 s off the step at 4.4 s; a clip that ends before
    # that step (106 frames, 4.38 s from first to last) is served, a longer one refused
    dt = 1001 / 24000
    assert plan_keyframes(dt, 30).index.size == 4  # 1.2 s: steps 0, 0.4, 0.8, 1.2 s
    assert plan_keyframes(dt, 106).index.size == 11
    for T in (107, 300):
        with pytest.raises(ConfigError, match="24 Hz is served"):
            plan_keyframes(dt, T)


def _toy_result(K, N=2):
    rng = np.random.default_rng(3)
    cam = np.cumsum(np.column_stack([np.full(K, 0.5), rng.normal(0, 0.05, K),
                                     rng.normal(0, 0.1, K)]), 0)
    cam[0] = 0
    pos = rng.normal(0, 3, (K, N, 2))
    pos[2:, 1] = np.nan  # track 1 leaves after keyframe 1
    A = rng.normal(0, 1, (K, N, 2, 2))
    pcov = A @ A.transpose(0, 1, 3, 2) + 0.1 * np.eye(2)
    pcov[np.isnan(pos[..., 0])] = np.nan
    B = rng.normal(0, 1, (K, 3, 3))
    ccov = B @ B.transpose(0, 2, 1) + 0.1 * np.eye(3)
    return Result(track_ids=np.arange(N), camera=cam, positions=pos, camera_cov=ccov,
                  positions_cov=pcov, raw_camera=cam + 0.1, raw_positions=pos + 0.1,
                  protocol="rollout",
                  extras={"refine_failed": np.array([False, True] + [False] * (K - 2)),
                          "timing_network_ms": np.ones(K), "raw_positions_cov": pcov})


def test_expanded_result_interpolates_between_keyframes():
    K, every = 5, 10
    kf = Keyframes(np.arange(K) * every, (K - 1) * every + 6, 0.04, 0.4)  # 6 rows past the last
    res = _toy_result(K)
    out = expand_result(res, kf)
    T = kf.input_T
    assert out.camera.shape == (T, 3) and out.positions.shape == (T, 2, 2)
    np.testing.assert_array_equal(out.extras["keyframe"], kf.mask)
    np.testing.assert_array_equal(out.camera[kf.index], res.camera)
    np.testing.assert_array_equal(out.positions_cov[kf.index], res.positions_cov)
    # row 13 lies 0.3 of the way from keyframe 1 to keyframe 2
    ref = geo.pose_interpolate(res.camera[1], res.camera[2], 0.3)
    np.testing.assert_allclose(out.camera[13], ref, atol=1e-12)
    np.testing.assert_allclose(out.positions[13, 0], 0.7 * res.positions[1, 0]
                               + 0.3 * res.positions[2, 0], atol=1e-12)
    np.testing.assert_allclose(out.camera_cov[13], 0.7 * res.camera_cov[1]
                               + 0.3 * res.camera_cov[2], atol=1e-12)
    # a track estimated on one side only is not estimated in between
    assert np.isnan(out.positions[13, 1]).all() and np.isfinite(out.positions[5, 1]).all()
    # past the last keyframe: the last step's motion continued, the last covariance held
    ref = geo.pose_interpolate(res.camera[K - 2], res.camera[K - 1], 1.5)
    np.testing.assert_allclose(out.camera[(K - 1) * every + 5], ref, atol=1e-12)
    np.testing.assert_allclose(out.camera_cov[T - 1], res.camera_cov[K - 1])
    # per-frame extras: flags from either neighbour, timings on keyframes only
    assert out.extras["refine_failed"][5] and out.extras["refine_failed"][15]
    assert not out.extras["refine_failed"][25]
    assert out.extras["timing_network_ms"].sum() == K
    # the covariances stay symmetric positive definite where estimated
    ok = np.isfinite(out.positions_cov[..., 0, 0])
    assert (np.linalg.eigvalsh(out.positions_cov[ok]) > 0).all()


def test_a_sequence_at_the_network_step_is_unchanged():
    seq = load_sequence(EXAMPLES / "hotel_ideal.npz")
    kf = plan_keyframes(seq.dt, seq.T)
    assert keyframe_sequence(seq, kf) is seq


def _short(src, T):
    seq = load_sequence(src)
    seq.boxes, seq.frame_ids = seq.boxes[:T], seq.frame_ids[:T]
    seq.gt_camera, seq.gt_positions = seq.gt_camera[:T], seq.gt_positions[:T]
    return seq


def test_25_fps_input_gives_the_2_5_hz_run_on_its_keyframes(tmp_path, capsys):
    # upsampled 10x: frame 10 k of the 25 fps file is frame k of the source, so the estimate
    # of every keyframe row must be the 2.5 Hz run's, and every row gets a result
    src = _short(EXAMPLES / "students_noisy.npz", 8)
    fast = upsample_sequence(src, 10, seed=1)
    assert fast.T == 71 and fast.dt == pytest.approx(0.04)
    np.testing.assert_array_equal(fast.boxes[::10], src.boxes)
    save_sequence(src, tmp_path / "slow.npz")
    save_sequence(fast, tmp_path / "fast.npz")
    slow_out = tmp_path / "s.npz"
    assert smooth_main([str(tmp_path / "slow.npz"), "--quiet", "--out", str(slow_out)]) == 0
    assert smooth_main([str(tmp_path / "fast.npz"), "--out", str(tmp_path / "f.npz")]) == 0
    assert "8 keyframes 0.4 s apart of 71 frames" in capsys.readouterr().err
    slow, quick = load_result(tmp_path / "s.npz"), load_result(tmp_path / "f.npz")
    assert quick.camera.shape == (71, 3)
    np.testing.assert_array_equal(quick.extras["keyframe"], np.arange(71) % 10 == 0)
    for k in ("camera", "positions", "camera_cov", "positions_cov", "raw_camera"):
        np.testing.assert_allclose(getattr(quick, k)[::10], getattr(slow, k), atol=1e-9,
                                   err_msg=k)
    assert np.isfinite(quick.camera).all()
    assert float(quick.extras["input_dt"]) == pytest.approx(0.04)


def test_smooth_refuses_a_rate_it_cannot_serve_and_goes_on(tmp_path, capsys):
    seq = _short(EXAMPLES / "hotel_ideal.npz", 6)
    save_sequence(seq, tmp_path / "a_good.npz")
    seq.dt = 0.3
    save_sequence(seq, tmp_path / "b_bad.npz")
    rc = smooth_main([str(tmp_path), "--quiet", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2
    line = [ln for ln in err.splitlines() if "b_bad" in ln]
    assert len(line) == 1 and "'dt'" in line[0] and "Traceback" not in err
    assert (tmp_path / "out" / "a_good.result.npz").is_file()
    assert not (tmp_path / "out" / "b_bad.result.npz").exists()


def test_rows_past_the_last_keyframe_hold_a_track_first_seen_there():
    K, every = 4, 10
    kf = Keyframes(np.arange(K) * every, (K - 1) * every + 5, 0.04, 0.4)
    res = _toy_result(K)
    res.positions[:, 1] = np.nan
    res.positions_cov[:, 1] = np.nan
    res.positions[K - 1, 1] = [1.0, 2.0]
    res.positions_cov[K - 1, 1] = np.eye(2) * 0.3
    out = expand_result(res, kf)
    np.testing.assert_allclose(out.positions[-1, 1], [1.0, 2.0])
    np.testing.assert_allclose(out.positions_cov[-1, 1], np.eye(2) * 0.3)


def test_unseen_variance_of_a_resampled_result_is_0_at_a_keyframes_box_only(tmp_path):
    """FORMAT.md's rule for a batch result's ``unseen_variance``: 0 where an estimated frame
    (a keyframe) has the track's box; a row between keyframes holds the linear interpolation
    of the two keyframes around it, so there a box may carry part of a neighbour's widening."""
    src = load_sequence(EXAMPLES / "students_noisy.npz").first_frames(10)
    save_sequence(upsample_sequence(src, 10, seed=1), tmp_path / "fast.npz")
    assert smooth_main([str(tmp_path / "fast.npz"), "--quiet", "--out",
                        str(tmp_path / "r.npz")]) == 0
    res = load_result(tmp_path / "r.npz")
    u, key, obs = (res.extras[k] for k in ("unseen_variance", "keyframe", "observed"))
    at_key_box = obs & key[:, None]
    assert at_key_box.sum() > 100 and (u[at_key_box] == 0).all()
    between = obs & ~key[:, None] & np.isfinite(u)
    assert (u[between] > 0).any()  # "0 at a box" is not the rule there
    k = np.flatnonzero(key)
    for a, b in zip(k[:-1], k[1:]):
        s = (np.arange(a + 1, b) - a) / (b - a)
        both = np.isfinite(u[a]) & np.isfinite(u[b])
        lerp = u[a][both] + s[:, None] * (u[b][both] - u[a][both])
        np.testing.assert_allclose(u[a + 1:b][:, both], lerp, rtol=1e-12, atol=1e-15)
    doc = " ".join((Path(__file__).resolve().parents[1] / "docs" / "FORMAT.md").read_text()
                   .split())
    assert "0 at a keyframe's box (between keyframes interpolated" in doc
    assert "0 at a box," not in doc
