"""Issue 15, crash-proof: bad input ends in a one-line error or a finite result, one failing
sequence never stops a folder, an interrupted run leaves only complete result files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import gtsam
import numpy as np
import pytest

from hybrid_vb import hybrid, inputs
from hybrid_vb.errors import FormatError
from hybrid_vb.sequence import load_result, load_sequence, save_sequence
from hybrid_vb.smooth import Estimator
from hybrid_vb.smooth import main as smooth_main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
HOTEL = EXAMPLES / "hotel_ideal.npz"
ROOT = Path(__file__).resolve().parents[1]


def short(src=HOTEL, T=8):
    seq = load_sequence(src)
    return replace(seq, boxes=seq.boxes[:T].copy(), gt_camera=seq.gt_camera[:T].copy(),
                   gt_positions=seq.gt_positions[:T].copy(), frame_ids=seq.frame_ids[:T].copy())


def above_horizon(seq, rows=20.0, columns=None):
    """Every box (of ``columns``) shifted up until its centre is ``rows`` px above ``cy``."""
    b = seq.boxes.copy()
    cols = slice(None) if columns is None else columns
    c = 0.5 * (b[:, cols, 1] + b[:, cols, 3])
    shift = c - seq.intrinsics[1, 2] + rows
    b[:, cols, 1] -= shift
    b[:, cols, 3] -= shift
    return replace(seq, boxes=b)


def tilted(seq, rows=20.0, columns=None):
    """Every box (of ``columns``) shifted up until its bottom edge (the feet) is ``rows`` px
    above ``cy``: wholly above the horizon, as from a camera tilted down or a wrong ``cy``."""
    b = seq.boxes.copy()
    cols = slice(None) if columns is None else columns
    shift = b[:, cols, 3] - seq.intrinsics[1, 2] + rows
    b[:, cols, 1] -= shift
    b[:, cols, 3] -= shift
    return replace(seq, boxes=b)


def huge_box(seq, value=1e30):
    b = seq.boxes.copy()
    t, n = np.argwhere(seq.observed)[3]
    b[t, n] = [value, value, 2 * value, 2 * value]
    return replace(seq, boxes=b), (t, n)


@pytest.fixture(scope="module")
def est():
    return Estimator()


def assert_finite_result(res, obs=None):
    assert np.isfinite(res.camera).all() and np.isfinite(res.raw_camera).all()
    for pos, cov in ((res.positions, res.positions_cov),
                     (res.raw_positions, res.extras["raw_positions_cov"])):
        est = np.isfinite(pos).all(-1)
        assert not np.isinf(pos).any()
        assert (est == np.isfinite(cov).all((-1, -2))).all()
        c = cov[est]
        np.testing.assert_allclose(c, np.swapaxes(c, -1, -2), atol=1e-9)
        if c.size:
            assert np.linalg.eigvalsh(c).min() > 0
    if obs is not None:
        assert np.isfinite(res.positions[obs]).all()


# --------------------------------------------------------------------------- the two crashes


def test_all_boxes_above_the_horizon_is_refused_in_one_line(tmp_path, capsys):
    src = save_sequence(tilted(short()), tmp_path / "tilted.npz")
    out = tmp_path / "r.npz"
    rc = smooth_main([str(src), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and not out.exists()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert str(src) in err and "none of the" in err and "horizon" in err and "cy = 360" in err


def test_one_absurd_box_is_dropped_and_counted(tmp_path, capsys):
    seq, (t, n) = huge_box(short())
    src = save_sequence(seq, tmp_path / "huge.npz")
    out = tmp_path / "r.npz"
    assert smooth_main([str(src), "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "dropped 1 unusable box" in cap.out and "absurd" in cap.err
    res = load_result(out)
    dropped = res.extras["dropped_boxes"]
    assert dropped.shape == (seq.T, seq.N) and dropped.sum() == 1 and dropped[t, n]
    obs = seq.observed & ~dropped
    assert_finite_result(res, obs)


def test_the_estimator_survives_both_crashes_without_the_rule(est):
    """The fallback alone (no box dropped) ends both crash cases in a finite estimate. Box
    centres above the horizon crash the half-height reprojection (the one-step protocol's,
    and the rollout's before it went through the feet, which these boxes' feet still allow)."""
    centre = replace(est.smoother_cfg, reproject="centre")
    for seq, cfg in ((above_horizon(short()), centre), (huge_box(short())[0], est.smoother_cfg)):
        run = hybrid.run_rollout(est.model, seq, cfg, smoothed_cov=True)
        assert run.refine_failed.any() and np.isfinite(run.camera).all()
        ok = np.isfinite(run.positions).all(-1)
        assert (ok == np.isfinite(run.positions_cov).all((-1, -2))).all()
        one = hybrid.run_one_step(est.model, seq, est.one_step_cfg)
        assert np.isfinite(one.camera).all()
    assert est.smoother_cfg.reproject == "foot"
    run = hybrid.run_rollout(est.model, above_horizon(short()), est.smoother_cfg)
    assert np.isfinite(run.camera).all()


# --------------------------------------------------------------------------- the rule


def test_rule_per_case():
    seq = short(T=4)
    W, H = seq.image_size
    cy = seq.intrinsics[1, 2]
    b = seq.boxes.copy()
    obs = np.argwhere(seq.observed)
    cases = {
        "foot_on_horizon": [600, cy - 80, 640, cy + 0.5],  # foot 0.5 px below: no depth
        "centre_above": [600, cy - 80, 640, cy + 40],  # foot below, centre 20 px above
        "left_of_image": [-90, 400, -10, 500],
        "below_image": [600, H + 5, 640, H + 90],
        "absurd": [600, 400, 640, 2e6],
        "partly_outside": [-20, 400, 30, 500],  # a person cut by the border: kept
        "far_but_fine": [600, cy - 2, 602, cy + 3],  # centre 0.5 px, foot 3 px below: kept
    }
    where = {}
    for (name, box), (t, n) in zip(cases.items(), obs):
        b[t, n] = box
        where[name] = (t, n)
    bad = inputs.unusable_boxes(replace(seq, boxes=b))
    for name, (t, n) in where.items():
        reason = [r for r in inputs.REASONS if getattr(bad, r)[t, n]]
        expect = {"foot_on_horizon": ["horizon"], "centre_above": ["horizon"],
                  "left_of_image": ["outside"], "below_image": ["outside"],
                  "absurd": ["absurd"]}.get(name, [])
        assert reason == expect, name
    assert bad.count == 5 and "5 unusable boxes dropped" in bad.describe()
    assert not inputs.unusable_boxes(seq).mask.any()  # the shipped example: nothing dropped
    # a camera below the half-height point sees centres above the horizon: only feet count
    low = replace(seq, boxes=b, camera_height=0.5)
    t, n = where["centre_above"]
    assert not inputs.unusable_boxes(low).mask[t, n]
    # without the centre clause (an estimator reprojecting the feet) only the feet count too
    loose = inputs.unusable_boxes(replace(seq, boxes=b), centre=False)
    assert not loose.mask[where["centre_above"]] and loose.horizon[where["foot_on_horizon"]]
    assert loose.count == 4
    cleaned, d = inputs.drop_unusable_boxes(replace(seq, boxes=b))
    assert not cleaned.observed[d.mask].any() and cleaned.observed.sum() == seq.observed.sum() - 5


def test_rule_refuses_absurd_cameras_and_keeps_empty_files():
    seq = short(T=3)
    for field, value, key in (("camera_height", 1e4, "camera_height"),
                              ("pedestrian_height", 40.0, "pedestrian_height"),
                              ("image_size", np.array([10**7, 720]), "image_size")):
        with pytest.raises(FormatError) as e:
            inputs.drop_unusable_boxes(replace(seq, **{field: value}), where="f.npz")
        assert f"'{key}'" in str(e.value) and "f.npz" in str(e.value)
    K = seq.intrinsics.copy()
    K[0, 0] = 1e30
    with pytest.raises(FormatError, match="'intrinsics'"):
        inputs.drop_unusable_boxes(replace(seq, intrinsics=K))
    empty = replace(seq, boxes=np.full_like(seq.boxes, np.nan))
    out, d = inputs.drop_unusable_boxes(empty)
    assert out is empty and d.count == 0


def test_some_tracks_above_the_horizon_are_dropped_not_refused(tmp_path, capsys):
    seq = tilted(short(), columns=slice(0, 3))
    src = save_sequence(seq, tmp_path / "s.npz")
    out = tmp_path / "r.npz"
    assert smooth_main([str(src), "--out", str(out), "--estimate", "smoothed"]) == 0
    res = load_result(out)
    d = res.extras["dropped_boxes"]
    assert d[:, :3][seq.observed[:, :3]].all() and not d[:, 3:].any()
    assert np.isnan(res.positions[:, :3]).all()  # never seen: never estimated
    assert_finite_result(res, seq.observed & ~d)
    assert "not below the horizon" in capsys.readouterr().err


def test_centres_above_the_horizon_count_only_for_a_model_that_reprojects_them(tmp_path):
    """A person taller than twice the camera height has the box centre above the horizon and
    the feet below it: the shipped rollout model reprojects the feet and keeps the box; a model
    calibrated to reproject the half-height point (vb_i_all_noisy.pt) drops it."""
    from hybrid_vb.estimator import DEFAULT_CHECKPOINT, ONE_STEP_CHECKPOINT, centre_rule

    seq = above_horizon(short(), rows=2.0, columns=slice(0, 3))
    feet = seq.boxes[..., 3] > seq.intrinsics[1, 2] + inputs.FOOT_MARGIN_PX
    assert feet[seq.observed].all()  # every foot still on the ground in view
    src = save_sequence(seq, tmp_path / "s.npz")
    assert not centre_rule(DEFAULT_CHECKPOINT, "rollout")
    assert centre_rule(ONE_STEP_CHECKPOINT, "rollout") and centre_rule(ONE_STEP_CHECKPOINT,
                                                                       "one-step")
    assert centre_rule(tmp_path / "missing.pt", "rollout")  # the Estimator names that one
    for ck, kept in ((DEFAULT_CHECKPOINT, True), (ONE_STEP_CHECKPOINT, False)):
        out = tmp_path / f"r_{ck.stem}.npz"
        assert smooth_main([str(src), "--out", str(out), "--checkpoint", str(ck), "--quiet"]) == 0
        d = load_result(out).extras["dropped_boxes"]
        assert not d[:, 3:].any()
        assert (not d.any()) if kept else d[:, :3][seq.observed[:, :3]].all()
        assert Estimator(ck).centre_rule("rollout") == (not kept)


# --------------------------------------------------------------------------- per-frame errors


def _moved_by(A: gtsam.Pose2, cam, cam_cov, pos, pos_cov):
    """The world moved rigidly by ``A`` (x -> A x), from gtsam: the camera and points mapped,
    their world-axes covariances J C J^T with J central differences of the maps."""
    def cam_map(x):
        m = A.compose(gtsam.Pose2(*x))
        return np.array([m.x(), m.y(), m.theta()])

    eps = 1e-6
    Jc = np.column_stack([_pose_diff(cam_map(cam + eps * e), cam_map(cam - eps * e)) / (2 * eps)
                          for e in np.eye(3)])
    Jp = np.column_stack([(A.transformFrom(pos + eps * e) - A.transformFrom(pos - eps * e))
                          / (2 * eps) for e in np.eye(2)])
    return cam_map(cam), Jc @ cam_cov @ Jc.T, A.transformFrom(pos), Jp @ pos_cov @ Jp.T


def _pose_diff(a, b):
    """a - b for [x, y, yaw], the yaw difference wrapped."""
    d = np.asarray(a, float) - np.asarray(b, float)
    d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
    return d


def test_reanchored_moves_the_network_estimate_rigidly():
    """reanchored against gtsam: the world moved by A = last_cam * prev_cam^-1 (the network's
    camera of t - 1 onto the recorded one); the camera at last_cam * step; covariances
    J C J^T with J the numerical Jacobians of the rigid maps; at seeded random values."""
    import torch

    from hybrid_vb.fallback import reanchored
    from hybrid_vb.model.rollout import State

    rng = np.random.default_rng(17)
    N = 3
    for _ in range(6):
        def state(cam):
            A = rng.normal(size=(3, 3))
            P = rng.normal(size=(N, 2, 2))
            return State(cam=torch.tensor(cam)[None], cam_cov=torch.tensor(A @ A.T)[None],
                         prev_ego=torch.zeros(1, 3, dtype=torch.float64),
                         has_prev_ego=torch.ones(1, dtype=torch.bool),
                         pos=torch.tensor(rng.uniform(-9, 9, (1, N, 2))),
                         pos_cov=torch.tensor(P @ P.swapaxes(-1, -2) + 0.1 * np.eye(2))[None],
                         vel=torch.tensor(rng.normal(size=(1, N, 2))),
                         has_state=torch.ones(1, N, dtype=torch.bool),
                         has_vel=torch.ones(1, N, dtype=torch.bool),
                         last_obs=torch.zeros(1, N, dtype=torch.long),
                         pos_std=torch.zeros(1, N), vel_std=torch.zeros(1, N),
                         ego_std=torch.zeros(1, 3))

        def pose():
            return np.r_[rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi)]

        prev, raw = state(pose()), state(pose())
        last, step = pose(), np.r_[rng.uniform(-1, 1, 2), rng.uniform(-0.5, 0.5)]
        out = reanchored(raw, prev, last, step)
        A = gtsam.Pose2(*last).compose(gtsam.Pose2(*prev.cam[0].numpy()).inverse())
        want_cam = gtsam.Pose2(*last).compose(gtsam.Pose2(*step))
        np.testing.assert_allclose(_pose_diff(out.cam[0].numpy(), [want_cam.x(), want_cam.y(),
                                                                 want_cam.theta()]), 0,
                                   atol=1e-12)
        c = raw.cam[0].numpy()
        _, cam_cov, _, _ = _moved_by(A, c, raw.cam_cov[0].numpy(), np.zeros(2), np.eye(2))
        np.testing.assert_allclose(out.cam_cov[0].numpy(), cam_cov, rtol=1e-7, atol=1e-9)
        for n in range(N):
            _, _, p, pc = _moved_by(A, c, np.eye(3), raw.pos[0, n].numpy(),
                                    raw.pos_cov[0, n].numpy())
            np.testing.assert_allclose(out.pos[0, n].numpy(), p, atol=1e-9)
            np.testing.assert_allclose(out.pos_cov[0, n].numpy(), pc, rtol=1e-7, atol=1e-9)
            np.testing.assert_allclose(out.vel[0, n].numpy(), A.rotation().rotate(
                raw.vel[0, n].numpy()), atol=1e-12)


def test_any_smoother_error_on_a_frame_falls_back_to_the_network(est, monkeypatch):
    """The failed frame keeps the network's estimate moved rigidly onto the estimate of
    t - 1 (checked against gtsam, :func:`_moved_by`), plus the frame's drift terms."""
    from hybrid_vb import online

    seq = short(T=10)
    real = hybrid.WindowSmoother.optimize
    calls = {"n": 0}

    def flaky(self):
        calls["n"] += 1
        if calls["n"] in (4, 5):
            raise ZeroDivisionError("a bug deep inside")
        return real(self)

    moves = []
    real_re = online.reanchored

    def spy(raw, prev, last_cam, step):
        moves.append((raw, prev.cam[0].double().numpy(), np.array(last_cam), np.array(step)))
        return real_re(raw, prev, last_cam, step)

    monkeypatch.setattr(hybrid.WindowSmoother, "optimize", flaky)
    monkeypatch.setattr(online, "reanchored", spy)
    run = hybrid.run_rollout(est.model, seq, est.smoother_cfg, smoothed_cov=True)
    assert run.refine_failed.sum() >= 1 and np.isfinite(run.camera).all()
    f = np.flatnonzero(run.refine_failed)
    assert np.isfinite(run.positions[f][seq.observed[f]]).all()
    assert len(moves) == len(f) == 1
    (t,), (raw, prev_cam, last_cam, step) = f, moves[0]
    np.testing.assert_array_equal(last_cam, run.camera[t - 1])
    A = gtsam.Pose2(*last_cam).compose(gtsam.Pose2(*prev_cam).inverse())
    d, dy = run.drift_var[t], run.yaw_drift_var[t]
    assert d > 0
    cam = gtsam.Pose2(*last_cam).compose(gtsam.Pose2(*step))
    # (the network's state is float32)
    np.testing.assert_allclose(_pose_diff(run.camera[t], [cam.x(), cam.y(), cam.theta()]), 0,
                               atol=1e-6)
    c = raw.cam[0].double().numpy()
    _, cam_cov, _, _ = _moved_by(A, c, raw.cam_cov[0].double().numpy(), np.zeros(2), np.eye(2))
    np.testing.assert_allclose(run.camera_cov[t], cam_cov + np.diag([d, d, dy]), rtol=1e-5,
                               atol=1e-12)
    held = np.flatnonzero(np.isfinite(run.positions[t, :, 0]))
    assert len(held) >= 3
    for n in held:
        _, _, p, pc = _moved_by(A, c, np.eye(3), raw.pos[0, n].double().numpy(),
                                raw.pos_cov[0, n].double().numpy())
        np.testing.assert_allclose(run.positions[t, n], p, atol=1e-6)
        np.testing.assert_allclose(run.positions_cov[t, n], pc + d * np.eye(2), rtol=1e-5,
                                   atol=1e-12)
    res = hybrid.to_result(seq, run, {"camera": run.camera, "camera_cov": run.camera_cov,
                                      "positions": run.positions,
                                      "positions_cov": run.positions_cov}, "rollout")
    assert_finite_result(res)


def test_a_network_error_on_a_frame_holds_the_last_state(est, monkeypatch):
    from hybrid_vb.model import rollout

    seq = short(T=8)
    real = rollout.Engine.predict

    def flaky(self, t, state):
        if t == 3:
            raise RuntimeError("cholesky: the factorization could not be completed")
        return real(self, t, state)

    monkeypatch.setattr(rollout.Engine, "predict", flaky)
    run = hybrid.run_rollout(est.model, seq, est.smoother_cfg)
    assert run.refine_failed[3] and np.isfinite(run.camera).all()
    np.testing.assert_allclose(run.camera[3], run.camera[2])
    # the held frame's covariances grow by its step of the drift ramp (the clock carries the
    # last step's std), and the window that starts there is anchored without the drift term,
    # so later frames do not count it twice
    d = run.drift_var
    assert d[3] > d[2] > 0
    from hybrid_vb.records import drift_variance

    assert d[3] == pytest.approx(drift_variance(est.smoother_cfg, 3, run.ego_std_sum[3]))
    I2 = np.eye(2)
    np.testing.assert_allclose(run.camera_cov[3, :2, :2] - d[3] * I2,
                               run.camera_cov[2, :2, :2] - d[2] * I2, rtol=1e-9, atol=1e-12)
    both = np.isfinite(run.positions_cov[2, :, 0, 0]) & np.isfinite(run.positions_cov[3, :, 0, 0])
    assert both.any()
    np.testing.assert_allclose(run.positions_cov[3, both] - d[3] * I2,
                               run.positions_cov[2, both] - d[2] * I2, rtol=1e-9, atol=1e-12)
    # after the restart the graph's own part is as before the failure (anchored on the drift
    # term too, the window's independent priors would each carry it: 2.3x here)
    own = [np.trace(run.camera_cov[t, :2, :2] - d[t] * I2) for t in (2, 4)]
    assert 0 < own[1] < 2 * own[0]


def test_keyboard_interrupt_is_never_swallowed(est, monkeypatch):
    def stop(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(hybrid.WindowSmoother, "optimize", stop)
    with pytest.raises(KeyboardInterrupt):
        hybrid.run_rollout(est.model, short(T=4), est.smoother_cfg)


def test_one_step_failure_keeps_the_network_estimate(est, monkeypatch):
    from hybrid_vb.model.rollout import one_step

    seq = short(T=6)
    real = hybrid.WindowSmoother.estimate

    def flaky(self, t):
        if t == 2:
            raise IndexError("map::at")
        return real(self, t)

    monkeypatch.setattr(hybrid.WindowSmoother, "estimate", flaky)
    run = hybrid.run_one_step(est.model, seq, est.one_step_cfg)
    raw = one_step(est.model, [seq])[0]
    assert run.refine_failed[2] and not run.refine_failed[3]
    np.testing.assert_allclose(run.camera[2], raw["camera"][2], atol=1e-5)
    ok = np.isfinite(run.positions[2, :, 0])
    np.testing.assert_allclose(run.positions[2][ok], raw["positions"][2][ok], atol=1e-4)


# --------------------------------------------------------------------------- folders


def _folder(tmp_path):
    d = tmp_path / "in"
    d.mkdir()
    save_sequence(short(T=6), d / "a_good.npz")
    save_sequence(tilted(short(T=6)), d / "b_tilted.npz")
    (d / "c_junk.npz").write_bytes(b"PK\x03\x04 this is no zip archive" * 3)
    save_sequence(short(EXAMPLES / "students_noisy.npz", T=6), d / "d_good.npz")
    np.savez(d / "e_nokey.npz", boxes=np.zeros((3, 1, 4)))
    save_sequence(huge_box(short(T=6))[0], d / "f_good_one_box_dropped.npz")
    (d / "notes.txt").write_text("not a sequence")
    return d


def test_folder_with_good_and_bad_files_processes_every_good_one(tmp_path, capsys,
                                                                 monkeypatch):
    d = _folder(tmp_path)
    res_dir = tmp_path / "res"
    from hybrid_vb import smooth

    real = smooth.Estimator.run

    def run(self, seq, *a, where="sequence", **k):  # a crash escaping one sequence
        if "d_good" in where:
            raise MemoryError("out of memory")
        return real(self, seq, *a, where=where, **k)

    monkeypatch.setattr(smooth.Estimator, "run", run)
    (tmp_path / "empty").mkdir()
    rc = smooth_main([str(d), str(tmp_path / "empty"), str(tmp_path / "gone.npz"), "--out",
                      str(res_dir)])
    cap = capsys.readouterr()
    assert rc == 2
    lines = [ln for ln in cap.err.splitlines() if ln.startswith("error: ")]
    assert "Traceback" not in cap.err
    named = {name: [ln for ln in lines if name in ln] for name in
             ("b_tilted", "c_junk", "d_good", "e_nokey", "empty", "gone.npz")}
    assert all(len(v) == 1 for v in named.values()), lines
    assert "not a .npz" in named["c_junk"][0] and "'format'" in named["e_nokey"][0]
    assert "MemoryError" in named["d_good"][0] and "no such file" in named["gone.npz"][0]
    assert "holds no .npz" in named["empty"][0]
    assert len(lines) == 6 and "6 of 8 sequences failed" in cap.err
    assert sorted(p.name for p in res_dir.iterdir()) == ["a_good.result.npz",
                                                        "f_good_one_box_dropped.result.npz"]
    assert "wrote 2 result files" in cap.out and "dropped 1 unusable box" in cap.out
    # the bad inputs are listed before anything runs
    first_run = cap.err.find("MemoryError")
    assert all(cap.err.find(n) < first_run for n in ("b_tilted", "c_junk", "e_nokey"))


def test_skip_existing_resumes_and_recomputes_a_broken_result(tmp_path, capsys, monkeypatch):
    d = tmp_path / "in"
    d.mkdir()
    for name in ("a", "b", "c"):
        save_sequence(short(T=5), d / f"{name}.npz")
    res_dir = tmp_path / "res"
    assert smooth_main([str(d), "--out", str(res_dir), "--quiet"]) == 0
    (res_dir / "b.result.npz").write_bytes(b"truncated")
    os.unlink(res_dir / "c.result.npz")
    from hybrid_vb import smooth

    seen = []
    real = smooth.Estimator.run

    def run(self, seq, *a, where="sequence", **k):
        seen.append(Path(where).name)
        return real(self, seq, *a, where=where, **k)

    monkeypatch.setattr(smooth.Estimator, "run", run)
    assert smooth_main([str(d), "--out", str(res_dir), "--skip-existing"]) == 0
    cap = capsys.readouterr()
    assert seen == ["b.npz", "c.npz"] and "skipped 1 input" in cap.err
    assert "3 sequences with ground truth (pooled)" in cap.out
    assert "fell back to the network on 0 of 15 frames" in cap.out  # the skipped one's too
    assert "wrote 2 result files" in cap.out
    for name in ("a", "b", "c"):
        load_result(res_dir / f"{name}.result.npz")
    # other options: the result is not the one asked for, so it is computed again
    seen.clear()
    assert smooth_main([str(d), "--out", str(res_dir), "--skip-existing", "--refine", "off",
                        "--quiet"]) == 0
    assert seen == ["a.npz", "b.npz", "c.npz"]
    # another model: its results are not those of the files there, computed again
    import shutil

    from hybrid_vb.estimator import DEFAULT_CHECKPOINT

    other = shutil.copy(DEFAULT_CHECKPOINT, tmp_path / "other.pt")
    seen.clear()
    assert smooth_main([str(d), "--out", str(res_dir), "--skip-existing", "--refine", "off",
                        "--checkpoint", str(other), "--quiet"]) == 0
    assert seen == ["a.npz", "b.npz", "c.npz"]
    assert str(load_result(res_dir / "a.result.npz").extras["checkpoint"]).startswith(
        "other.pt:")


def _start_and_stop(cmd, res_dir, sig, after_new=1):
    """Run ``cmd``, send ``sig`` once ``after_new`` more result files exist; returns the
    process (finished) and its stderr."""
    before = len(list(res_dir.glob("*.result.npz"))) if res_dir.is_dir() else 0
    # a launcher that ignores SIGINT (a background job of a non-interactive shell, nohup)
    # passes that on, and Python then installs no KeyboardInterrupt handler: restore it
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if res_dir.is_dir() and len(list(res_dir.glob("*.result.npz"))) >= before + after_new:
            break
        time.sleep(0.02)
    time.sleep(0.1)  # into the next file
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    return proc, err


def _only_complete_results(res_dir):
    written = sorted(res_dir.glob("*.result.npz"))
    for p in written:
        load_result(p)  # complete, valid files only
    assert not [p.name for p in res_dir.iterdir() if p.name.endswith(".npz")
                and p not in written]
    return written


def test_an_interrupted_run_leaves_only_complete_result_files(tmp_path):
    d = tmp_path / "in"
    d.mkdir()
    for k in range(6):
        save_sequence(short(T=24), d / f"s{k}.npz")
    res_dir = tmp_path / "res"
    cmd = [sys.executable, "-m", "hybrid_vb.smooth", str(d), "--out", str(res_dir), "--quiet"]
    # a killed process: no handler runs, yet every result file present is complete
    proc, _ = _start_and_stop(cmd, res_dir, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL, "the run ended before it was killed"
    n_killed = len(_only_complete_results(res_dir))
    assert 0 < n_killed < 6
    stale = {p.name for p in res_dir.glob("*.tmp")}  # what a killed writer may leave
    # Ctrl-C on the rerun: it goes on where the killed one stopped, and stops cleanly
    proc, err = _start_and_stop(cmd + ["--skip-existing"], res_dir, signal.SIGINT)
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    n_int = len(_only_complete_results(res_dir))
    assert n_killed < n_int < 6
    assert {p.name for p in res_dir.glob("*.tmp")} <= stale  # an interrupted writer cleans up
    # and a last rerun finishes the folder
    r = subprocess.run(cmd + ["--skip-existing"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert len(_only_complete_results(res_dir)) == 6
