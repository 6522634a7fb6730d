"""Property-based tests (hypothesis) of issue 15: random valid sequences — any camera, any
number of tracks and frames, gaps, reappearing ids — always give finite results whose
covariances are symmetric positive definite; random corruptions of valid files always give a
one-line refusal or such a result, never a traceback.

Deterministic (``derandomize=True``, no example database) and bounded: few, short examples
(T 2-8, N 0-6) and one estimator loaded once for the module.
"""

from __future__ import annotations

import contextlib
import functools
import io
import math
import tempfile
from pathlib import Path
from unittest import mock

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybrid_vb import geometry as geo
from hybrid_vb import smooth
from hybrid_vb.sequence import Sequence, load_result, validate_result_arrays

# a global bound on the examples keeps the file at a few seconds; derandomized: CI-stable
SETTINGS = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
MODES = [("rollout", True, "online"), ("rollout", True, "smoothed"),
         ("rollout", False, "online"), ("one-step", True, "online"),
         ("one-step", False, "online")]
PEDESTRIAN_WIDTH = 0.5  # m


@functools.lru_cache(maxsize=1)
def estimator() -> smooth.Estimator:
    return smooth.Estimator()


# --------------------------------------------------------------------------- generators


def _visible(boxes: np.ndarray, depth: np.ndarray, W: int, H: int, cy: float,
             centre_rule: bool) -> np.ndarray:
    """(T, N) bool: what a detector reports — in front of the camera, overlapping the image,
    feet (and, for a camera above the half-height point, centres) below the horizon."""
    with np.errstate(invalid="ignore"):
        ok = (depth > 0.5) & np.isfinite(boxes).all(-1)
        ok &= (boxes[..., 2] > 1) & (boxes[..., 0] < W - 1) & (boxes[..., 3] > 1)
        ok &= boxes[..., 1] < H - 1
        ok &= (boxes[..., 2] - boxes[..., 0] > 1) & (boxes[..., 3] - boxes[..., 1] > 1)
        ok &= boxes[..., 3] > cy + 2.0
        if centre_rule:
            ok &= 0.5 * (boxes[..., 1] + boxes[..., 3]) > cy + 0.5
        ok &= (np.abs(boxes) < 1e5).all(-1)
    return ok


@st.composite
def sequences(draw) -> Sequence:
    """A sequence as a detector would report it: random camera (intrinsics, image, height,
    path), random walkers projected with :func:`hybrid_vb.geometry.box_from_ground`, pixel
    noise, random gaps (ids that leave and come back), with ground truth."""
    dt = draw(st.sampled_from([0.4, 0.2]))
    T = draw(st.integers(3 if dt < 0.4 else 2, 8))
    N = draw(st.integers(0, 6))
    W, H = draw(st.integers(320, 1920)), draw(st.integers(240, 1080))
    hfov = math.radians(draw(st.floats(40.0, 140.0)))
    fx = 0.5 * W / math.tan(0.5 * hfov)
    fy = fx * draw(st.floats(0.9, 1.1))
    cx, cy = 0.5 * W * draw(st.floats(0.8, 1.2)), 0.5 * H * draw(st.floats(0.8, 1.2))
    cam_h = draw(st.floats(0.4, 3.0))
    ped_h = draw(st.floats(1.4, 2.0))
    speed = draw(st.floats(0.0, 2.0))  # m/s
    turn = draw(st.floats(-0.6, 0.6))  # rad/s
    noise = draw(st.sampled_from([0.0, 1.0, 3.0]))  # px
    gap = draw(st.floats(0.0, 0.5))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    cam = np.zeros((T, 3))
    cam[0] = [*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi)]
    for t in range(1, T):
        yaw = cam[t - 1, 2] + turn * dt + rng.normal(0, 0.02)
        step = speed * dt * (1 + rng.normal(0, 0.1))
        cam[t] = [cam[t - 1, 0] + step * np.cos(yaw), cam[t - 1, 1] + step * np.sin(yaw),
                  geo.wrap_angle(yaw)]
    # walkers start in front of the first camera, within its field of view, and walk straight
    depth0 = rng.uniform(2.0, 15.0, N)
    lat0 = depth0 * np.tan(0.5 * hfov) * rng.uniform(-0.9, 0.9, N)
    start = np.array([geo.transform_from(cam[0], np.array([a, b])) for a, b in
                      zip(depth0, lat0)]).reshape(N, 2)
    vel = rng.uniform(-1.5, 1.5, (N, 2))
    world = start[None] + vel[None] * (np.arange(T) * dt)[:, None, None]  # (T, N, 2)
    heights = ped_h * rng.uniform(0.9, 1.1, N)
    rel = np.stack([geo.transform_to(cam[t], world[t]) for t in range(T)]).reshape(T, N, 2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        boxes = np.asarray(geo.box_from_ground(rel, heights[None], PEDESTRIAN_WIDTH, cam_h, K))
    boxes = boxes.reshape(T, N, 4) + rng.normal(0, noise, (T, N, 4))
    seen = _visible(boxes, rel[..., 0], W, H, cy, cam_h > 0.5 * ped_h)
    seen &= rng.random((T, N)) >= gap
    boxes[~seen] = np.nan
    ids = rng.choice(10**6, N, replace=False).astype(np.int64)
    return Sequence(dt=dt, intrinsics=K, image_size=np.array([W, H]), camera_height=cam_h,
                    pedestrian_height=ped_h, track_ids=ids, boxes=boxes, gt_camera=cam,
                    gt_positions=world, frame_ids=np.arange(T) * 10)


# --------------------------------------------------------------------------- checks


def _check_pairs(pos: np.ndarray, cov: np.ndarray, what: str) -> None:
    assert not np.isinf(pos).any(), what
    est = np.isfinite(pos).all(-1)
    assert (est == np.isfinite(cov).all((-1, -2))).all(), f"{what}: estimate without cov"
    assert np.isnan(pos[~est]).all() and np.isnan(cov[~est]).all(), what
    c = cov[est]
    if c.size:
        np.testing.assert_allclose(c, np.swapaxes(c, -1, -2), atol=1e-9, err_msg=what)
        assert np.linalg.eigvalsh(c).min() > 0, f"{what}: not positive definite"


def _check_camera(cam: np.ndarray, cov: np.ndarray, what: str) -> None:
    assert np.isfinite(cam).all(), what
    assert np.isfinite(cov).all(), f"{what}: covariance"
    np.testing.assert_allclose(cov, np.swapaxes(cov, -1, -2), atol=1e-9, err_msg=what)
    w = np.linalg.eigvalsh(cov)
    scale = np.maximum(np.abs(cov).max((-1, -2)), 1e-300)
    assert (w[0] >= -1e-9 * scale[0]).all(), f"{what}: frame 0 (the gauge) not PSD"
    assert (w[1:].min(-1) > 0).all(), f"{what}: not positive definite"


def check_result(res, T: int, N: int) -> None:
    """Finite cameras, positions finite exactly where their covariance is, every covariance
    symmetric positive definite (the first camera's, the gauge, semi-definite)."""
    assert res.camera.shape == (T, 3) and res.positions.shape == (T, N, 2)
    validate_result_arrays(res.to_arrays())
    ex = res.extras
    _check_camera(res.camera, res.camera_cov, "camera")
    _check_camera(res.raw_camera, ex["raw_camera_cov"], "raw_camera")
    _check_pairs(res.positions, res.positions_cov, "positions")
    _check_pairs(res.raw_positions, ex["raw_positions_cov"], "raw_positions")
    for pre in ("smoothed", "online"):
        if f"{pre}_positions_cov" in ex:
            _check_camera(ex[f"{pre}_camera"], ex[f"{pre}_camera_cov"], f"{pre}_camera")
            _check_pairs(ex[f"{pre}_positions"], ex[f"{pre}_positions_cov"], f"{pre}_positions")
    if res.protocol == "rollout":
        np.testing.assert_allclose(res.camera[0], 0, atol=1e-6)


# --------------------------------------------------------------------------- properties


@SETTINGS
@given(seq=sequences(), mode=st.sampled_from(MODES))
def test_valid_sequences_give_finite_results_with_spd_covariances(seq, mode):
    protocol, refine, estimate = mode
    res, _, _ = estimator().run(seq, protocol, refine, estimate=estimate, where="gen.npz")
    check_result(res, seq.T, seq.N)
    assert not res.extras["dropped_boxes"].any()  # what a detector reports is all usable
    # every box of an estimated frame is estimated (other rows: interpolated where both sides
    # of the row are, hybrid_vb.framerate)
    key = seq.observed & res.extras["keyframe"][:, None]
    assert np.isfinite(res.raw_positions[key]).all() and np.isfinite(res.positions[key]).all()


CORRUPTIONS = ("nan", "inf", "huge", "negative", "zero", "swap", "shape", "dtype", "missing",
               "object", "format", "empty", "garbage", "truncate")


def _corrupt(arrays: dict, kind: str, rng: np.random.Generator) -> dict | bytes:
    """``arrays`` (a valid file's) with one corruption of ``kind``; raw bytes for the kinds
    that break the file itself."""
    a = {k: np.array(v) for k, v in arrays.items()}
    numeric = sorted(k for k, v in a.items() if v.dtype.kind in "fiu" and v.size)
    key = str(rng.choice(numeric))
    if kind in ("nan", "inf", "huge", "negative", "zero"):
        v = a[key].astype(np.float64)
        i = int(rng.integers(v.size))
        value = {"nan": np.nan, "inf": float(rng.choice([np.inf, -np.inf])),
                 "huge": float(rng.choice([1e30, -1e30, 1e300, 1e7])),
                 "negative": -abs(v.flat[i]) - 1.0, "zero": 0.0}[kind]
        v.flat[i] = value
        integer = a[key].dtype.kind in "iu" and kind in ("negative", "zero")
        a[key] = v.astype(a[key].dtype) if integer else v
    elif kind == "swap":
        b = a["boxes"].copy()
        obs = np.argwhere(np.isfinite(b[..., 0]))
        if len(obs):
            t, n = obs[int(rng.integers(len(obs)))]
            j = int(rng.integers(2))
            b[t, n, [j, j + 2]] = b[t, n, [j + 2, j]]
        a["boxes"] = b
    elif kind == "shape":
        v = a[key]
        a[key] = v[..., :-1] if v.ndim and v.shape[-1] > 1 else np.stack([v, v])
    elif kind == "dtype":
        to = rng.choice(["str", "bool", "complex"])
        a[key] = a[key].astype({"str": str, "bool": bool, "complex": complex}[str(to)])
    elif kind == "missing":
        del a[str(rng.choice(sorted(a)))]
    elif kind == "object":
        a[key] = np.array([{"x": 1}, None], dtype=object)
    elif kind == "format":
        a["format"] = np.array(str(rng.choice(["hybrid_vb.sequence/2", "", "result"])))
    elif kind == "empty":
        a["boxes"] = a["boxes"][:0]
    elif kind == "garbage":
        return rng.bytes(int(rng.integers(0, 400)))
    elif kind == "truncate":
        buf = io.BytesIO()
        np.savez(buf, **a)
        data = buf.getvalue()
        return data[:int(rng.integers(0, len(data)))]
    return a


@settings(SETTINGS, max_examples=60)
@given(seq=sequences(), kind=st.sampled_from(CORRUPTIONS), seed=st.integers(0, 2**31 - 1),
       protocol=st.sampled_from(["rollout", "one-step"]))
def test_corrupted_files_give_a_one_line_refusal_or_a_finite_result(seq, kind, seed,
                                                                   protocol):
    bad = _corrupt(seq.to_arrays(), kind, np.random.default_rng(seed))
    with tempfile.TemporaryDirectory() as d:
        path, out = Path(d) / "walk.npz", Path(d) / "walk.result.npz"
        if isinstance(bad, bytes):
            path.write_bytes(bad)
        else:
            np.savez(path, **bad)
        err, txt = io.StringIO(), io.StringIO()
        est = estimator()  # loaded once, handed to the CLI
        with mock.patch.object(smooth, "Estimator", lambda *a, **k: est), \
                contextlib.redirect_stderr(err), contextlib.redirect_stdout(txt):
            rc = smooth.main([str(path), "--out", str(out), "--quiet", "--protocol", protocol])
        lines = err.getvalue().splitlines()
        assert "Traceback" not in err.getvalue()
        assert rc in (0, 2)
        if rc == 0:
            assert not lines, lines
            res = load_result(out)
            check_result(res, res.T, res.N)
        else:
            assert len(lines) == 1 and lines[0].startswith("error: ") and str(path) in lines[0]
            assert not out.exists()
