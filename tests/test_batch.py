"""``smooth --estimate batch`` (issue 11, item 4): the whole sequence in one graph, solved
once; its marginals against a dense inverse of the information matrix; the failure path."""

from __future__ import annotations

from pathlib import Path

import gtsam
import numpy as np
import pytest

from hybrid_vb import geometry as geo
from hybrid_vb import hybrid
from hybrid_vb.estimator import DEFAULT_CHECKPOINT
from hybrid_vb.model.checkpoint import load_checkpoint
from hybrid_vb.online import OnlineCore
from hybrid_vb.sequence import load_result, load_sequence
from hybrid_vb.smooth import main as smooth_main
from hybrid_vb.smoother import SmootherConfig, pkey, xkey

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def loaded():
    model, _, calib, _ = load_checkpoint(DEFAULT_CHECKPOINT)
    return model, SmootherConfig.from_dict(calib["smoother"])


def _short(T=10):
    seq = load_sequence(EXAMPLES / "students_noisy.npz")
    s = type(seq)(**{**seq.__dict__})
    for k in ("boxes", "gt_camera", "gt_positions"):
        setattr(s, k, getattr(seq, k)[:T].copy())
    s.frame_ids = None
    return s


def _core_run(model, cfg, seq):
    core = OnlineCore(model, seq, cfg, smoothed="batch")
    core.reserve(range(seq.N))
    for t in range(seq.T):
        core.step({int(n): seq.boxes[t, n] for n in np.flatnonzero(seq.observed[t])})
    reads = core.finish()
    return core, reads


def _dim(key: int) -> int:
    return {"x": 3, "b": 1}.get(chr(gtsam.Symbol(key).chr()), 2)


def test_batch_marginals_equal_the_dense_inverse_of_the_whole_graph(loaded):
    from dataclasses import replace

    model, cfg = loaded
    cfg = replace(cfg, batch_unseen_sigma=None)  # the graph's own marginals (widening: below)
    seq = _short()
    core, reads = _core_run(model, cfg, seq)
    sm = core.batch.sm
    assert core.batch_failed is None and [r.t for r in reads] == list(range(seq.T))
    assert sm.frames() == list(range(seq.T))  # nothing marginalised
    # nothing frozen: the only linear factors are the (exactly linear) constant-velocity ones
    assert all(len(f.frames) == 3 for f in sm.factors
               if isinstance(f.factor, gtsam.LinearContainerFactor))
    # converged: one more Gauss-Newton step from the batch values is nil
    gfg = sm.graph().linearize(sm.values)
    assert np.max(np.abs(gfg.optimize().vector())) < 1e-4
    # dense information matrix of every factor at the solution, inverted by numpy
    keys = list(sm.values.keys())
    A, _ = gfg.jacobian(gtsam.Ordering(keys))
    cov = np.linalg.inv(A.T @ A)
    start = np.cumsum([0] + [_dim(k) for k in keys])
    col = {k: slice(start[i], start[i + 1]) for i, k in enumerate(keys)}
    slot_of = core.slot_of
    for r in reads:
        t = r.t
        X = xkey(t)
        cam_body = cov[col[X], col[X]]
        np.testing.assert_allclose(r.camera_cov, geo.rotate_cov_world(cam_body, r.camera[2]),
                                   rtol=1e-6, atol=1e-12)
        for m in sm.tracks[t]:
            P = pkey(t, m)
            np.testing.assert_allclose(r.positions_cov[slot_of[m]], cov[col[P], col[P]],
                                       rtol=1e-6, atol=1e-12)
        # the joint marginal (camera with its tracks) too, not only the diagonal blocks
        jk = [X] + [pkey(t, m) for m in sm.tracks[t]]
        idx = np.concatenate([np.arange(start[keys.index(k)], start[keys.index(k) + 1])
                              for k in jk])
        np.testing.assert_allclose(sm._joint_cov(jk), cov[np.ix_(idx, idx)], rtol=1e-6,
                                   atol=1e-12)


def test_batch_uses_later_frames_the_online_estimate_could_not(loaded):
    model, cfg = loaded
    seq = _short()
    on = hybrid.run_rollout(model, seq, cfg)
    ba = hybrid.run_rollout(model, seq, cfg, batch=True, batch_speed_prior=False)
    # the same online run underneath
    np.testing.assert_array_equal(on.camera, ba.camera)
    np.testing.assert_array_equal(on.positions, ba.positions)
    assert ba.batch_failed is None
    # the last frame is read from the same factors either way, the first ones are not
    assert np.abs(ba.smoothed_camera[1:-3] - on.camera[1:-3]).max() > 1e-4
    # every later frame adds information: never less certain than online (both with drift);
    # the last frame has the same factors, read at another linearisation point
    for t in range(1, seq.T - 1):
        assert np.trace(ba.smoothed_camera_cov[t]) <= np.trace(on.camera_cov[t]) * (1 + 1e-6)
    # (within 1 % of the matrix's size: an off-diagonal entry 1e-3 of the diagonal moves by
    # more than 1 % of itself with the linearisation point)
    d = ba.smoothed_camera_cov[-1] - on.camera_cov[-1]
    assert np.linalg.norm(d) <= 1e-2 * np.linalg.norm(on.camera_cov[-1])
    # the default batch also holds the speed prior (more factors: more certain still, and
    # another estimate)
    bs = hybrid.run_rollout(model, seq, cfg, batch=True)
    assert np.abs(bs.smoothed_camera - ba.smoothed_camera).max() > 1e-3
    for t in range(1, seq.T):
        assert np.trace(bs.smoothed_camera_cov[t]) <= np.trace(ba.smoothed_camera_cov[t]) * 1.01


def test_a_frame_without_network_prediction_leaves_the_online_estimate_flagged(
        loaded, monkeypatch):
    from hybrid_vb.model.stream_engine import StreamEngine

    model, cfg = loaded
    seq = _short()
    orig = StreamEngine.predict

    def broken(self, t, state):
        if t == 4:
            raise RuntimeError("forced for the test")
        return orig(self, t, state)

    monkeypatch.setattr(StreamEngine, "predict", broken)
    run = hybrid.run_rollout(model, seq, cfg, batch=True)
    assert run.refine_failed[4] and "frame 4" in run.batch_failed
    np.testing.assert_array_equal(run.smoothed_camera, run.camera)
    np.testing.assert_array_equal(run.smoothed_camera_cov, run.camera_cov)


def test_cli_writes_the_batch_under_the_main_keys(tmp_path, capsys):
    src = EXAMPLES / "hotel_ideal.npz"
    out = tmp_path / "b.result.npz"
    assert smooth_main([str(src), "--estimate", "batch", "--out", str(out)]) == 0
    assert "the batch estimate" in capsys.readouterr().out
    res = load_result(out)
    ex = res.extras
    assert str(ex["estimate_kind"]) == "batch" and not bool(ex["batch_failed"])
    assert np.isnan(ex["batch_unsettled"]) and str(ex["batch_solve"]) == "gn"
    assert "online_camera" in ex and "online_positions_cov" in ex
    assert not np.array_equal(res.camera, ex["online_camera"])
    ok = np.isfinite(res.positions_cov[..., 0, 0])
    np.linalg.cholesky(res.positions_cov[ok])
    np.linalg.cholesky(res.camera_cov)
    assert smooth_main([str(src), "--estimate", "batch", "--refine", "off", "--out",
                        str(tmp_path / "x.npz")]) == 2
    assert "--estimate batch needs --refine on" in capsys.readouterr().err


def test_speed_prior_option_reaches_the_graphs(tmp_path):
    src = EXAMPLES / "hotel_ideal.npz"
    runs = {}
    for kind, prior in (("online", "default"), ("online", "on"), ("batch", "default"),
                        ("batch", "off")):
        out = tmp_path / f"{kind}_{prior}.result.npz"
        assert smooth_main([str(src), "--estimate", kind, "--speed-prior", prior, "--out",
                            str(out), "--quiet"]) == 0
        runs[kind, prior] = load_result(out)
        assert str(runs[kind, prior].extras["speed_prior"]) == prior
    # default: the online window has no speed prior, the batch graph has one
    assert not np.array_equal(runs["online", "on"].camera, runs["online", "default"].camera)
    np.testing.assert_array_equal(runs["batch", "off"].extras["online_camera"],
                                  runs["online", "default"].camera)
    assert not np.array_equal(runs["batch", "off"].camera, runs["batch", "default"].camera)


def test_drift_held_in_a_covariance_graph_widens_the_batch_marginals_and_adds_no_ramp(loaded):
    """``batch_drift="graph"`` (an option measured and not shipped, docs/RESULTS.md): the
    estimate is the batch's, the reads' covariances are the marginals of a copy of the graph
    whose learned priors share one drift variable, at the batch solution; they carry no ramp and
    are never narrower than the graph's own (a variable with a prior only adds uncertainty),
    and the drift variable's marginal is what the reads' covariances grow with."""
    from dataclasses import replace

    from hybrid_vb.smoother_base import wkey

    model, cfg = loaded
    seq = _short(12)
    ramp_core, ramp = _core_run(model, cfg, seq)
    for frame in ("world", "body"):
        gcfg = replace(cfg, batch_drift="graph", batch_drift_frame=frame)
        core, reads = _core_run(model, gcfg, seq)
        assert core.batch.drift_in_graph and not ramp_core.batch.drift_in_graph
        cov = core.batch.cov
        assert cov.values.exists(wkey()) and cov.common_drift[1:] == ("network", frame)
        n_w = sum(wkey() in list(f.factor.keys()) for f in cov.factors)
        assert n_w > seq.T  # its prior and every step's learned priors
        for a, b in zip(reads, ramp):
            np.testing.assert_array_equal(a.camera, b.camera)
            assert a.cfg.drift_sigma is None  # no ramp is added on top
            # the graph's own marginal (the ramp run's reads carry it, the ramp is added later)
            assert np.linalg.eigvalsh(a.camera_cov - b.camera_cov).min() > -1e-9
            for n, c in a.positions_cov.items():
                assert np.linalg.eigvalsh(c - b.positions_cov[n]).min() > -1e-9
        assert np.trace(reads[-1].camera_cov[:2, :2]) > np.trace(ramp[-1].camera_cov[:2, :2])
    with pytest.raises(ValueError, match="batch_drift"):
        _core_run(model, replace(cfg, batch_drift="both"), seq)


def _pushed_off(values, rng, sd_xy: float, sd_theta: float):
    """A copy of ``values`` with every pose and point moved by a seeded normal draw (poses
    ``sd_xy`` m and ``sd_theta`` rad, points ``sd_xy`` m per axis); 1-vectors kept."""
    start = gtsam.Values()
    for k in values.keys():
        if _dim(k) == 3:
            p = values.atPose2(k)
            d = rng.normal(0.0, [sd_xy, sd_xy, sd_theta])
            start.insert(k, gtsam.Pose2(p.x() + d[0], p.y() + d[1], p.theta() + d[2]))
        elif _dim(k) == 2:
            start.insert(k, values.atPoint2(k) + rng.normal(0.0, sd_xy, 2))
        else:  # a 1-vector (the odometry's yaw bias; none without odometry)
            start.insert(k, values.atVector(k))
    return start


def _assert_same_values(a, b, tol: float = 1e-9):
    for k in a.keys():
        if _dim(k) == 3:
            assert a.atPose2(k).equals(b.atPose2(k), tol)
        elif _dim(k) == 2:
            np.testing.assert_allclose(a.atPoint2(k), b.atPoint2(k), atol=tol)


def _drift_scales(cov) -> dict[int, float]:
    """Per frame t, the scale of V_t in the covariance graph's relative-position drift factors
    (keys pose, point, V): the ratio of the whitened Jacobian's V block to its point block."""
    from hybrid_vb.smoother_base import vkey

    out: dict[int, float] = {}
    vkeys = {vkey(t): t for t in cov.frames()}
    for f in cov.factors:
        keys = list(f.factor.keys())
        if len(keys) != 3 or keys[2] not in vkeys or chr(gtsam.Symbol(keys[1]).chr()) == "x":
            continue
        A, _ = f.factor.linearize(cov.values).jacobian()
        if A.shape != (2, 7):
            continue
        k = np.linalg.norm(A[:, 5:7]) / np.linalg.norm(A[:, 3:5])
        t = vkeys[keys[2]]
        assert out.get(t, k) == pytest.approx(k, rel=1e-9)
        out[t] = k
    return out


def test_walking_drift_graph_marginals_are_its_dense_inverse_at_the_batch_solution(loaded):
    """``batch_drift="walk"`` (an option measured on val, not shipped): the estimate is the
    batch's; the reads' covariances are the marginals of a copy of the graph whose learned
    priors of step t carry a drift velocity V_t walking from step to step (prior and walk
    std from the config; times the step's network ego std with the "network" clock), taken at
    the batch solution with V = 0: equal to the inverse of that graph's dense information
    matrix, never narrower than the batch graph's own, and no ramp added."""
    from dataclasses import replace

    from hybrid_vb.smoother_base import vkey

    model, cfg = loaded
    # the relative-position priors held against camera t - 1, where they carry V_t (held
    # against camera t, the shipped rel_anchor, they are blind to it and carry none)
    cfg = replace(cfg, batch_unseen_sigma=None, rel_anchor="previous")
    seq = _short(9)
    ramp_core, ramp = _core_run(model, cfg, seq)
    traces, scales = {}, {}
    for clock, floor in (("steps", 0.0), ("network", 0.0), ("network", 0.05)):
        wcfg = replace(cfg, batch_drift="walk", batch_drift_sigma=0.1, batch_drift_walk=0.05,
                       batch_drift_walk_clock=clock, batch_drift_walk_floor=floor)
        core, reads = _core_run(model, wcfg, seq)
        cov = core.batch.cov
        assert core.batch.drift_in_graph and cov.walk_clock == clock
        assert cov.walk_floor == floor
        assert all(cov.values.exists(vkey(t)) for t in range(1, seq.T))
        walks = [f for f in cov.factors if isinstance(f.factor, gtsam.BetweenFactorPoint2)
                 and vkey(1) in list(f.factor.keys())]
        assert len(walks) == 1  # V_1 -> V_2
        keys = list(cov.values.keys())
        A, _ = cov.graph().linearize(cov.values).jacobian(gtsam.Ordering(keys))
        dense = np.linalg.inv(A.T @ A)
        start = np.cumsum([0] + [_dim(k) for k in keys])
        col = {k: slice(start[i], start[i + 1]) for i, k in enumerate(keys)}
        for a, b in zip(reads, ramp):
            np.testing.assert_array_equal(a.camera, b.camera)
            assert a.cfg.drift_sigma is None
            X = xkey(a.t)
            np.testing.assert_allclose(a.camera_cov,
                                       geo.rotate_cov_world(dense[col[X], col[X]], a.camera[2]),
                                       rtol=1e-6, atol=1e-12)
            assert np.linalg.eigvalsh(a.camera_cov - b.camera_cov).min() > -1e-9
            for n, c in a.positions_cov.items():
                assert np.linalg.eigvalsh(c - b.positions_cov[n]).min() > -1e-9
        traces[clock, floor] = np.trace(reads[-1].camera_cov[:2, :2])
        scales[clock, floor] = _drift_scales(cov)
    assert traces["steps", 0.0] != pytest.approx(traces["network", 0.0], rel=1e-3)
    # what V_t weighs in step t's relative-position priors (d e / d V = scale d e / d P): 1 on
    # the steps' clock, the network's std on its clock, hypot(floor, std) with a floor
    net = scales["network", 0.0]
    assert set(net) == set(range(1, seq.T)) and scales["steps", 0.0].keys() == net.keys()
    np.testing.assert_allclose(list(scales["steps", 0.0].values()), 1.0, rtol=1e-9)
    assert 0.0 < min(net.values()) and max(net.values()) < 1.0
    for t, v in scales["network", 0.05].items():
        assert v == pytest.approx(np.hypot(0.05, net[t]), rel=1e-9)
    # a floor only adds drift to every step: wider than the network clock alone
    assert traces["network", 0.05] > traces["network", 0.0] * (1 + 1e-3)
    for bad in (dict(batch_drift_walk=0.0), dict(batch_drift_walk_clock="hours"),
                dict(batch_drift_walk_floor=-0.01), dict(batch_drift_walk_floor=0.02)):
        with pytest.raises(ValueError, match="batch_drift_walk"):
            _core_run(model, replace(cfg, batch_drift="walk", **bad), seq)


def test_batch_tracks_out_of_view_widen_with_the_frames_to_their_nearest_box(loaded):
    """``batch_unseen_sigma``: a track without a box at frame t gets ``(sigma k)^2 I`` more in
    its world and relative covariances, ``k`` the frames to its nearest box (either side); a
    track with a box and the estimate are untouched."""
    from dataclasses import replace

    from hybrid_vb.batch import unseen_gap

    assert unseen_gap(5, [1, 2, 9]) == 3 and unseen_gap(2, [1, 2, 9]) == 0
    assert unseen_gap(0, [3]) == 3 and unseen_gap(12, [3, 8]) == 4 and unseen_gap(4, []) == -1
    model, cfg = loaded
    seq = _short(14)
    sig = 0.2
    _, plain = _core_run(model, replace(cfg, batch_unseen_sigma=None), seq)
    core, wide = _core_run(model, replace(cfg, batch_unseen_sigma=sig), seq)
    n_unseen = 0
    for a, b in zip(wide, plain):
        np.testing.assert_array_equal(a.camera, b.camera)
        np.testing.assert_array_equal(a.camera_cov, b.camera_cov)
        for n, c in a.positions_cov.items():
            np.testing.assert_array_equal(a.positions[n], b.positions[n])
            obs = np.flatnonzero(seq.observed[:, n])  # slot n is column n (reserve above)
            k = int(np.abs(obs - a.t).min())
            add = (sig * k) ** 2 * np.eye(2)
            np.testing.assert_allclose(c, b.positions_cov[n] + add, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(a.rel_cov[n], b.rel_cov[n] + add, rtol=1e-12,
                                       atol=1e-15)
            n_unseen += k > 0
    assert n_unseen > 0


def test_batch_reads_take_their_own_seen_scale_and_range_term(loaded):
    """``batch_rel_seen_scale = m``, ``batch_rel_range_px = a`` with ``rel_range_world=False``:
    the batch's reads of a track with a box at the frame have their relative covariance times
    m plus the range term's closed form (smoother_solve.range_variance, of the read's own
    relative position), everything else of the batch (estimates, world covariances, tracks
    out of view, also under ``rel_unseen_scale``) and the online estimate but its tracks out
    of view (times ``rel_unseen_scale``) are untouched; with full odometry readings
    the batch reads out as the online window does."""
    from dataclasses import replace

    from hybrid_vb.smoother_solve import range_variance

    model, cfg = loaded
    seq = _short(12)
    m, a = 0.8, 0.7

    def run(c):
        core = OnlineCore(model, seq, c, smoothed="batch")
        core.reserve(range(seq.N))
        online = [core.step({int(n): seq.boxes[t, n] for n in np.flatnonzero(seq.observed[t])})
                  for t in range(seq.T)]
        return online, core.finish()

    on0, plain = run(cfg)
    u = 2.5  # rel_unseen_scale: the online reads' tracks out of view; not the batch's
    on1, reads = run(replace(cfg, batch_rel_seen_scale=m, batch_rel_range_px=a,
                             rel_range_world=False, rel_unseen_scale=u))
    online_unseen = 0
    for t, (r0, r1) in enumerate(zip(on0, on1)):  # the online estimate: the same to the bit
        np.testing.assert_array_equal(r1.camera, r0.camera)
        online_unseen += sum(not seq.observed[t, n] for n in r0.rel_cov)
        for n in r0.rel_cov:
            np.testing.assert_array_equal(r1.rel_cov[n], r0.rel_cov[n] if seq.observed[t, n]
                                          else u * r0.rel_cov[n])
            np.testing.assert_array_equal(r1.positions_cov[n], r0.positions_cov[n])
    assert online_unseen > 0
    seen = unseen = 0
    for b, w in zip(plain, reads):
        np.testing.assert_array_equal(w.camera, b.camera)
        np.testing.assert_array_equal(w.camera_cov, b.camera_cov)
        for n in b.positions:
            np.testing.assert_array_equal(w.positions[n], b.positions[n])
            np.testing.assert_array_equal(w.positions_cov[n], b.positions_cov[n])
            if seq.observed[b.t, n]:  # slot n is column n (reserve above)
                rel = geo.transform_to(b.camera, b.positions[n])
                add = range_variance(rel[None], seq.intrinsics[1, 1], seq.camera_height, a)[0]
                assert np.trace(add) > 1e-8
                np.testing.assert_allclose(w.rel_cov[n], m * b.rel_cov[n] + add, rtol=1e-9,
                                           atol=1e-15)
                seen += 1
            else:
                np.testing.assert_array_equal(w.rel_cov[n], b.rel_cov[n])
                unseen += 1
    assert seen > 20 and unseen > 0
    full = replace(cfg, batch_rel_seen_scale=m, batch_rel_range_px=a,
                   rel_unseen_scale=u).with_full_odometry()
    # with a wheel the batch reads its seen tracks as the online window does without odometry
    assert full.batch_rel_range_px is None
    assert (full.rel_seen_scale if full.batch_rel_seen_scale is None
            else full.batch_rel_seen_scale) == cfg.rel_seen_scale
    assert full.rel_unseen_scale == 1.0
    with pytest.raises(ValueError, match="batch_rel_range_px"):
        _core_run(model, replace(cfg, batch_rel_range_px=-1.0), seq)
    with pytest.raises(ValueError, match="batch_rel_seen_scale"):
        _core_run(model, replace(cfg, batch_rel_seen_scale=0.0), seq)


def test_full_odometry_window_reads_take_their_own_scales(loaded):
    """``odometry_rel_seen_scale = m``, ``odometry_rel_unseen_scale = k`` on a walk with wheel
    readings: the window's (online) reads have a seen track's relative covariance times m and
    a track's out of view times k; the estimates, the world covariances and every batch read
    are unchanged to the bit, the batch's seen tracks read out as without odometry."""
    from dataclasses import replace

    from hybrid_vb.hybrid import odometry_steps

    model, cfg = loaded
    seq = load_sequence(EXAMPLES / "students_wheel.npz")
    T = 12
    seq = replace(seq, boxes=seq.boxes[:T].copy(), gt_camera=seq.gt_camera[:T].copy(),
                  gt_positions=seq.gt_positions[:T].copy(), odometry=seq.odometry[:T - 1].copy(),
                  frame_ids=None)
    odo = odometry_steps(seq)
    m, k = 0.8, 0.2

    def run(c):
        core = OnlineCore(model, seq, c, smoothed="batch", full_odometry=True)
        core.reserve(range(seq.N))
        online = [core.step({int(n): seq.boxes[t, n] for n in np.flatnonzero(seq.observed[t])},
                            None if t == 0 else odo[t]) for t in range(seq.T)]
        return core, online, core.finish()

    plain_cfg = replace(cfg, odometry_rel_seen_scale=None, odometry_rel_unseen_scale=None)
    c0, on0, b0 = run(plain_cfg)
    c1, on1, b1 = run(replace(cfg, odometry_rel_seen_scale=m, odometry_rel_unseen_scale=k))
    assert c0.cfg.rel_seen_scale == cfg.rel_seen_scale and c0.cfg.batch_rel_seen_scale is None
    assert c1.cfg.rel_seen_scale == m and c1.cfg.batch_rel_seen_scale == cfg.rel_seen_scale
    seen = unseen = 0
    for t, (r0, r1) in enumerate(zip(on0, on1)):
        np.testing.assert_array_equal(r1.camera, r0.camera)
        np.testing.assert_array_equal(r1.camera_cov, r0.camera_cov)
        for n in r0.rel_cov:
            np.testing.assert_array_equal(r1.positions[n], r0.positions[n])
            np.testing.assert_array_equal(r1.positions_cov[n], r0.positions_cov[n])
            f = m if seq.observed[t, n] else k
            np.testing.assert_allclose(r1.rel_cov[n], f * r0.rel_cov[n], rtol=1e-12, atol=0)
            seen += bool(seq.observed[t, n])
            unseen += not seq.observed[t, n]
    assert seen > 20 and unseen > 0
    for a, b in zip(b1, b0):  # the batch's reads: as without these fields
        np.testing.assert_array_equal(a.camera, b.camera)
        for n in b.positions:
            np.testing.assert_array_equal(a.positions[n], b.positions[n])
            np.testing.assert_array_equal(a.positions_cov[n], b.positions_cov[n])
            np.testing.assert_array_equal(a.rel_cov[n], b.rel_cov[n])
    plain = replace(cfg, odometry_rel_seen_scale=m, odometry_rel_unseen_scale=k)
    assert plain.rel_seen_scale == cfg.rel_seen_scale  # without readings: not applied
    for name in ("odometry_rel_seen_scale", "odometry_rel_unseen_scale"):
        with pytest.raises(ValueError, match=name):
            _core_run(model, replace(cfg, **{name: -1.0}), _short(3))


def test_guarded_batch_solve_reaches_gtsams_levenberg_marquardt_optimum(loaded):
    """``batch_solve="guarded"`` (session 16): from values pushed off the solution, the solve
    never ends above its start and ends at the optimum gtsam's own Levenberg-Marquardt
    optimizer finds from the same start, on the real batch graph of the example."""
    from dataclasses import replace

    model, cfg = loaded
    seq = _short(12)
    core, _ = _core_run(model, replace(cfg, batch_solve="guarded"), seq)
    sm = core.batch.sm
    assert core.batch_failed is None
    g = sm.graph()
    rng = np.random.default_rng(16)
    start = _pushed_off(sm.values, rng, 0.3, 0.05)
    err0 = g.error(start)
    sm.values = start
    err = sm.optimize()
    assert err <= err0 and err == pytest.approx(g.error(sm.values))
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-12)
    params.setMaxIterations(200)
    lm = gtsam.LevenbergMarquardtOptimizer(g, start, params).optimize()
    assert err == pytest.approx(g.error(lm), rel=1e-6)
    # the same optimum (a weakly held track moves by a millimetre between the two solvers'
    # stopping points, at a relative error difference below 1e-9)
    for k in lm.keys():
        if _dim(k) == 3:
            a, b = sm.values.atPose2(k), lm.atPose2(k)
            np.testing.assert_allclose([a.x(), a.y(), a.theta()], [b.x(), b.y(), b.theta()],
                                       atol=5e-3)
        elif _dim(k) == 2:
            np.testing.assert_allclose(sm.values.atPoint2(k), lm.atPoint2(k), atol=5e-3)


def test_batch_solve_mode_is_checked(loaded):
    from dataclasses import replace

    from hybrid_vb.batch import BatchSmoother

    model, cfg = loaded
    seq = _short(4)
    core, _ = _core_run(model, cfg, seq)
    sm = core.batch.sm
    sm.cfg = replace(sm.cfg, batch_solve="newton")
    with pytest.raises(ValueError, match="batch_solve"):
        sm.optimize()
    assert isinstance(sm, BatchSmoother)


def _solved_like_gn_then_pushed_off(loaded, mode: str):
    """The example's batch solved with ``batch_solve=mode``, checked equal to ``"gn"``'s
    (no rise there), and ``(its smoother, its graph, a start pushed far off)``: seed 1, from
    which plain Gauss-Newton rises at step 8 and ends in a two-cycle."""
    from dataclasses import replace

    model, cfg = loaded
    seq = _short(12)
    gn, _ = _core_run(model, cfg, seq)
    other, _ = _core_run(model, replace(cfg, batch_solve=mode), seq)
    _assert_same_values(gn.batch.sm.values, other.batch.sm.values)
    sm = other.batch.sm
    return sm, sm.graph(), _pushed_off(sm.values, np.random.default_rng(1), 1.0, 0.2)


def _plain_errors(g, start, cfg, to_first_rise: bool) -> list[float]:
    """The graph errors of plain Gauss-Newton's iterates from ``start``, by hand (gtsam's own
    linear solve), the start's first: up to the first rise, or to ``cfg.step_tol`` /
    ``cfg.max_iters``."""
    errs, v = [g.error(start)], start
    for _ in range(cfg.max_iters):
        delta = g.linearize(v).optimize()
        v = v.retract(delta)
        errs.append(g.error(v))
        if to_first_rise and errs[-1] > errs[-2]:
            break
        if not to_first_rise and np.abs(delta.vector()).max() < cfg.step_tol:
            break
    return errs


def test_stop_batch_solve_is_plain_gauss_newton_until_the_error_rises(loaded):
    """``batch_solve="stop"``: the Gauss-Newton iterates of the plain solve, kept up to the
    first step that raises the graph error; on the example (no rise) the same estimate as
    ``"gn"``, and from values pushed far off never above its start nor above the best
    plain iterate seen before the rise."""
    from dataclasses import replace

    sm, g, start = _solved_like_gn_then_pushed_off(loaded, "stop")
    errs = _plain_errors(g, start, sm.cfg, to_first_rise=True)
    assert errs[-1] > errs[-2] and len(errs) < sm.cfg.max_iters + 1  # it rose
    sm.values = start
    err = sm.optimize()
    assert err <= errs[0]
    assert err == pytest.approx(min(errs), rel=1e-9)
    # "guarded" goes on from there with damped steps: lower still
    sm.values = start
    sm.cfg = replace(sm.cfg, batch_solve="guarded")
    assert sm.optimize() < err - 1e-3


def test_best_batch_solve_keeps_plain_gauss_newtons_lowest_iterate(loaded):
    """``batch_solve="best"``: on the example (the error falls to the end) the estimate of
    ``"gn"``; from a start where plain Gauss-Newton rises, the lowest error of all its
    iterates up to its cap (computed here by hand, through the rise), not the last one, and
    never above ``"stop"``'s (the lowest before the first rise)."""
    from dataclasses import replace

    sm, g, start = _solved_like_gn_then_pushed_off(loaded, "best")
    errs = _plain_errors(g, start, sm.cfg, to_first_rise=False)
    first_rise = next(i for i in range(1, len(errs)) if errs[i] > errs[i - 1])
    assert first_rise < len(errs) - 1  # it rose before its last iterate
    assert min(errs) < errs[-1] * (1 - 1e-6)  # (it ends in a two-cycle above its lowest)
    sm.values = start
    err = sm.optimize()
    assert err == pytest.approx(min(errs), rel=1e-9) and err == pytest.approx(g.error(sm.values))
    assert err <= min(errs[:first_rise]) * (1 + 1e-12)
    sm.values = start
    sm.cfg = replace(sm.cfg, batch_solve="stop")
    assert sm.optimize() >= err * (1 - 1e-12)


def test_checked_batch_solves_keep_their_best_values_when_the_system_turns_indeterminate(
        loaded, monkeypatch):
    """A linear system that turns indeterminate after the first step (gtsam raising in the
    elimination, injected here at the 5th step; on a val walk with 70 frames without a box it
    comes at the 11th, the error grown 366 -> 7e8) ends ``best`` and ``stop`` at the lowest of
    the plain iterates before it (by hand) and ``guarded`` lower still, by damped steps; one
    at the first step is a failure, as with plain Gauss-Newton."""
    from dataclasses import replace

    from hybrid_vb.batch import BatchSmoother
    from hybrid_vb.smoother import SmootherFailure

    sm, g, start = _solved_like_gn_then_pushed_off(loaded, "best")
    errs = _plain_errors(g, start, sm.cfg, to_first_rise=True)
    assert len(errs) > 5  # the first rise comes after the injected failure
    orig = BatchSmoother._gn_step
    calls = {"n": 0, "at": 5}

    def flaky(gfg, ordering):
        calls["n"] += 1
        if calls["n"] == calls["at"]:
            raise RuntimeError("Indeterminant linear system detected (forced for the test)")
        return orig(gfg, ordering)

    monkeypatch.setattr(BatchSmoother, "_gn_step", staticmethod(flaky))
    got = {}
    for mode in ("best", "stop", "guarded"):
        sm.cfg = replace(sm.cfg, batch_solve=mode)
        sm.values, calls["n"] = start, 0
        got[mode] = sm.optimize()
        assert calls["n"] == 5 or mode == "guarded"
        assert got[mode] == pytest.approx(g.error(sm.values))
    assert got["best"] == pytest.approx(min(errs[:5]), rel=1e-7)  # (another ordering)
    assert got["stop"] == pytest.approx(min(errs[:5]), rel=1e-7)
    assert got["guarded"] < got["best"] - 1e-3
    calls["at"] = 1
    for mode in ("best", "guarded"):
        sm.cfg = replace(sm.cfg, batch_solve=mode)
        sm.values, calls["n"] = start, 0
        with pytest.raises(SmootherFailure, match="Indeterminant"):
            sm.optimize()


def test_cli_batch_solve_option_reaches_the_batch_and_the_skip_check(tmp_path, capsys):
    """``--batch-solve``: recorded in the result, taken by the batch's solve (guarded goes on
    past plain Gauss-Newton's cap to the optimum: another estimate), part of what
    ``--skip-existing`` compares, and refused without the batch."""
    src = EXAMPLES / "hotel_ideal.npz"
    runs = {}
    for mode in ("gn", "guarded"):
        out = tmp_path / f"{mode}.result.npz"
        assert smooth_main([str(src), "--batch-solve", mode, "--out", str(out), "--quiet"]) == 0
        runs[mode] = load_result(out)
        assert str(runs[mode].extras["batch_solve"]) == mode
    np.testing.assert_array_equal(runs["gn"].extras["online_camera"],
                                  runs["guarded"].extras["online_camera"])
    assert not np.array_equal(runs["gn"].camera, runs["guarded"].camera)
    # the default is gn: a rerun without the option skips the gn result, not the guarded one
    before = (tmp_path / "guarded.result.npz").stat().st_mtime_ns
    assert smooth_main([str(src), "--out", str(tmp_path / "guarded.result.npz"), "--quiet",
                        "--skip-existing"]) == 0
    assert (tmp_path / "guarded.result.npz").stat().st_mtime_ns != before
    assert str(load_result(tmp_path / "guarded.result.npz").extras["batch_solve"]) == "gn"
    assert smooth_main([str(src), "--estimate", "online", "--batch-solve", "stop", "--out",
                        str(tmp_path / "x.npz")]) == 2
    assert "--batch-solve stop needs --estimate batch" in capsys.readouterr().err


def test_skip_existing_compares_with_the_checkpoints_own_batch_solve(tmp_path):
    """Without ``--batch-solve`` a run takes the checkpoint calibration's solve, and
    ``--skip-existing`` compares a result with that one, not with the config's default: a
    checkpoint calibrated with ``guarded`` keeps its result on a rerun, and a result written
    with ``--batch-solve gn`` is recomputed."""
    import torch

    from hybrid_vb.estimator import DEFAULT_CHECKPOINT, calibrated_batch_solve

    ck = torch.load(DEFAULT_CHECKPOINT, map_location="cpu", weights_only=True)
    ck["calibration"]["smoother"]["batch_solve"] = "guarded"
    path = tmp_path / "guarded.pt"
    torch.save(ck, path)
    assert calibrated_batch_solve(path, "rollout") == "guarded"
    assert calibrated_batch_solve(DEFAULT_CHECKPOINT, "rollout") == "gn"
    assert calibrated_batch_solve(tmp_path / "missing.pt", "rollout") == "gn"
    src, out = EXAMPLES / "hotel_ideal.npz", tmp_path / "r.result.npz"
    base = [str(src), "--checkpoint", str(path), "--out", str(out), "--quiet"]
    assert smooth_main(base) == 0
    assert str(load_result(out).extras["batch_solve"]) == "guarded"
    before = out.stat().st_mtime_ns
    assert smooth_main(base + ["--skip-existing"]) == 0
    assert out.stat().st_mtime_ns == before  # the same solve: kept
    assert smooth_main(base + ["--batch-solve", "gn", "--skip-existing"]) == 0
    assert out.stat().st_mtime_ns != before  # another solve asked: recomputed
    assert str(load_result(out).extras["batch_solve"]) == "gn"


def test_unsettled_batch_is_flagged_only_for_plain_gauss_newton_stopped_by_its_cap(loaded):
    """``BatchGraph.unsettled``: None after the example's solve (settled: its last step below
    a millimetre); the last step's largest entry when plain Gauss-Newton is cut at its
    cap while still taking metre steps (two iterations from a start pushed 1 m off), and None
    again for the same cut solve with ``batch_solve="best"``."""
    from dataclasses import replace

    from hybrid_vb.batch import UNSETTLED_STEP

    model, cfg = loaded
    core, _ = _core_run(model, cfg, _short(12))
    graph = core.batch
    sm = graph.sm
    assert graph.unsettled is None and core.batch_unsettled is None
    assert sm.last_step < 1e-3  # (at its cap of 30: 2e-5, a slow two-cycle)
    start = _pushed_off(sm.values, np.random.default_rng(1), 1.0, 0.2)
    sm.cfg = replace(sm.cfg, max_iters=2)
    sm.values = start
    sm.optimize()
    assert sm.iterations == 2 and sm.last_step > UNSETTLED_STEP
    assert graph.unsettled == pytest.approx(sm.last_step)
    assert core.batch_unsettled == graph.unsettled
    sm.cfg = replace(sm.cfg, batch_solve="best")
    sm.values = start
    sm.optimize()
    assert sm.last_step > UNSETTLED_STEP and graph.unsettled is None


def test_cli_says_when_the_batch_did_not_settle(tmp_path, capsys, monkeypatch):
    """The warning and ``batch_unsettled`` through the whole main job: with the bound lowered
    below the example's last step at its cap (0.25), the result holds that step and ``smooth``
    names the file and the solve to try; the estimate itself is unchanged."""
    import hybrid_vb.batch as batch

    src = EXAMPLES / "hotel_ideal.npz"
    out = tmp_path / "a.result.npz"
    assert smooth_main([str(src), "--out", str(out), "--quiet"]) == 0
    settled = load_result(out)
    assert np.isnan(settled.extras["batch_unsettled"])
    assert "did not settle" not in capsys.readouterr().err
    monkeypatch.setattr(batch, "UNSETTLED_STEP", 1e-9)
    out2 = tmp_path / "b.result.npz"
    assert smooth_main([str(src), "--out", str(out2), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "hotel_ideal.npz: the batch's Gauss-Newton did not settle" in err
    assert "try --batch-solve guarded, which converges" in err
    res = load_result(out2)
    assert 1e-9 < float(res.extras["batch_unsettled"]) < 1.0  # (0.25: under the real bound)
    np.testing.assert_array_equal(res.camera, settled.camera)


def test_the_result_says_what_the_widening_added(tmp_path):
    """``unseen_variance`` (T, N) of a batch result: the positions and relative covariances
    minus it (times I) are those of the same run without the widening (the graph's own read),
    it is ``(sigma k)^2`` with ``k`` the frames to the track's nearest box (0 at a box), NaN
    where there is no estimate; it survives save / load; an online result has no such key."""
    from dataclasses import replace

    from hybrid_vb import Estimator
    from hybrid_vb.sequence import save_result

    seq = _short(14)
    est = Estimator()
    sig = est.smoother_cfg.batch_unseen_sigma
    assert sig and sig > 0
    wide = est.run(seq, "rollout", refine=True, estimate="batch")[0]
    est.smoother_cfg = replace(est.smoother_cfg, batch_unseen_sigma=None)
    plain = est.run(seq, "rollout", refine=True, estimate="batch")[0]
    save_result(wide, tmp_path / "r.npz")
    u = load_result(tmp_path / "r.npz").extras["unseen_variance"]
    np.testing.assert_array_equal(u, wide.extras["unseen_variance"])
    assert u.shape == (seq.T, seq.N)
    np.testing.assert_array_equal(wide.positions, plain.positions)
    has = np.isfinite(wide.positions).all(-1)
    assert np.array_equal(np.isfinite(u), has) and (u[has] > 0).sum() > 5
    for t, n in zip(*np.nonzero(has)):
        k = int(np.abs(np.flatnonzero(seq.observed[:, n]) - t).min())
        assert u[t, n] == pytest.approx((sig * k) ** 2, rel=1e-12, abs=0.0)
        add = u[t, n] * np.eye(2)
        np.testing.assert_allclose(wide.positions_cov[t, n] - add, plain.positions_cov[t, n],
                                   rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(wide.rel_positions_cov[t, n] - add,
                                   plain.rel_positions_cov[t, n], rtol=1e-12, atol=1e-15)
    assert np.nanmax(plain.extras["unseen_variance"]) == 0.0
    online = est.run(seq, "rollout", refine=True, estimate="online")[0]
    assert "unseen_variance" not in online.extras
