"""Calibration pieces with known answers: robust spread, NEES scales, drift in95, the camera's
motion-change RMS."""

import numpy as np
import pytest
from capped_writes import run_capped  # tests/capped_writes.py

from hybrid_vb import calibration as C
from hybrid_vb import geometry as geo
from hybrid_vb.data import render as R
from hybrid_vb.smoother import SmootherConfig


def test_robust_std_of_gaussian_samples_with_outliers():
    rng = np.random.default_rng(5)
    x = np.r_[rng.normal(0, 2.0, 20000), np.full(200, 1e3), [np.nan]]
    assert C.robust_std(x) == pytest.approx(2.0, rel=0.03)


def test_scales_from_nees_put_the_95_percent_quantile_on_chi_square():
    rng = np.random.default_rng(6)
    # errors with twice the variance the covariances claim: every NEES doubles
    e2 = 2.0 * rng.chisquare(2, 200000)
    e1 = 3.0 * rng.chisquare(1, (200000, 3))
    cfg = SmootherConfig()
    C.scales_from_nees(cfg, {"ego": np.zeros(0), "rel": e2, "vel": e2 / 2, "ego_axes": e1})
    assert cfg.rel_scale == pytest.approx(2.0, rel=0.02)
    assert cfg.vel_scale == pytest.approx(1.0, rel=0.02)
    np.testing.assert_allclose(cfg.ego_scale, 3.0, rtol=0.02)


def test_in95_with_drift_matches_the_chi_square_share():
    rng = np.random.default_rng(7)
    n, t, sigma = 50000, 20.0, 0.05
    cov = np.tile(np.diag([0.04, 0.09]), (n, 1, 1))
    # errors drawn with the covariance plus the drift (t sigma)^2 I: in95 must be 0.95
    full = cov + (t * sigma) ** 2 * np.eye(2)
    E = np.einsum("nij,nj->ni", np.linalg.cholesky(full), rng.standard_normal((n, 2)))
    F = np.full(n, t)
    assert C.in95_with_drift(E, cov, F, sigma) == pytest.approx(0.95, abs=0.005)
    assert C.in95_with_drift(E, cov, F, 0.0) < 0.6


def test_the_yaw_drift_bisection_recovers_the_drift_of_one_dof_errors():
    # yaw residuals (1 dof): errors drawn with variance v + (Y sigma)^2, Y a clock that differs
    # per entry; the pooled bisection the yaw fit runs lands on sigma, at 1 dof's 95 %
    rng = np.random.default_rng(9)
    n, sigma = 60000, 0.8
    v = rng.uniform(0.001, 0.01, n)
    Y = rng.uniform(0.05, 0.5, n)
    E = (np.sqrt(v + (Y * sigma) ** 2) * rng.standard_normal(n))[:, None]
    Cv = v[:, None, None]
    assert C.in95_with_drift(E, Cv, Y, sigma) == pytest.approx(0.95, abs=0.004)
    assert C.in95_with_drift(E, Cv, Y, 0.0) < 0.7
    got = C.drift_for_groups([(E, Cv, Y)], target=0.95, bounds=(1e-3, 100.0), rule="pooled")
    assert got == pytest.approx(sigma, rel=0.03)


def _drift_group(rng, n, t, sigma):
    cov = np.tile(np.diag([0.04, 0.09]), (n, 1, 1))
    full = cov + (t * sigma) ** 2 * np.eye(2)
    E = np.einsum("nij,nj->ni", np.linalg.cholesky(full), rng.standard_normal((n, 2)))
    return E, cov, np.full(n, t)


def test_drift_for_groups_takes_the_worst_camera():
    rng = np.random.default_rng(8)
    # two cameras drifting at 0.02 and 0.06 m/step and one needing no drift at all
    a = _drift_group(rng, 40000, 20.0, 0.02)
    b = _drift_group(rng, 40000, 20.0, 0.06)
    none = _drift_group(rng, 40000, 20.0, 0.0)
    sigma = C.drift_for_groups([a, b, none], target=0.95)
    # each group's own bisection lands on its true drift; the worst one decides
    assert sigma == pytest.approx(0.06, rel=0.05)
    assert C.in95_with_drift(*a, sigma) > 0.95
    assert C.in95_with_drift(*b, sigma) == pytest.approx(0.95, abs=0.005)
    assert C.drift_for_groups([none], target=0.9) is None


def test_drift_for_groups_pooled_hits_the_target_on_all_cameras_together():
    rng = np.random.default_rng(9)
    groups = [_drift_group(rng, 40000, 20.0, 0.06), _drift_group(rng, 40000, 20.0, 0.06)]
    # two cameras with the same true drift: pooled, the bisection lands on it
    sigma = C.drift_for_groups(groups, target=0.95, rule="pooled")
    assert sigma == pytest.approx(0.06, rel=0.05)
    # one camera drifting less: the pooled sigma lies between, below the worst camera's
    groups[1] = _drift_group(rng, 40000, 20.0, 0.02)
    pooled = C.drift_for_groups(groups, target=0.95, rule="pooled")
    worst = C.drift_for_groups(groups, target=0.95, rule="worst")
    assert 0.02 < pooled < worst
    E, Cv, F = (np.concatenate([g[i] for g in groups]) for i in range(3))
    assert C.in95_with_drift(E, Cv, F, pooled) == pytest.approx(0.95, abs=0.003)
    with pytest.raises(ValueError, match="rule"):
        C.drift_for_groups(groups, rule="best")


def test_worst_ratio_is_the_largest_on_over_off_ratio():
    off = [{"dx": 1.0, "dt": 2.0}, {"dx": 0.5, "dt": 1.0}]
    better = [{"dx": 0.9, "dt": 1.8}, {"dx": 0.45, "dt": 0.95}]
    assert C.worst_ratio(better, off) == pytest.approx(0.95)
    # one camera worse on dt only: that camera's dt decides
    mixed = [{"dx": 0.5, "dt": 1.0}, {"dx": 0.4, "dt": 1.1}]
    assert C.worst_ratio(mixed, off) == pytest.approx(1.1)


def test_camera_accel_sigma_of_a_known_motion():
    seq = next(s for s in R.render_scene("hotel", "intra", "val", R.RenderConfig()) if s.T >= 10)
    steps = np.tile([0.5, 0.0, 0.0], (seq.T - 1, 1))
    steps[::2, 0] += 0.1  # the forward step alternates 0.6 / 0.5 m: every change is 0.1 m
    cam = [np.array([1.0, 2.0, 0.3])]
    for d in steps:
        cam.append(geo.pose_compose(cam[-1], d))
    seq.gt_camera = np.array(cam)
    fwd, left, yaw = C.camera_accel_sigma([seq])
    assert fwd == pytest.approx(0.1, rel=1e-9)
    assert left == pytest.approx(1e-4) and yaw == pytest.approx(1e-4)  # the floor


def _short(path, T):
    from hybrid_vb.sequence import load_sequence

    seq = load_sequence(path)
    seq.boxes, seq.gt_camera = seq.boxes[:T], seq.gt_camera[:T]
    seq.gt_positions, seq.frame_ids = seq.gt_positions[:T], seq.frame_ids[:T]
    return seq


def test_candidate_metrics_in_worker_processes_equal_the_serial_ones():
    from pathlib import Path

    from hybrid_vb.calibration import candidate_metrics
    from hybrid_vb.model.checkpoint import load_checkpoint
    from hybrid_vb.smoother import SmootherConfig

    root = Path(__file__).resolve().parents[1]
    model, _, calib, _ = load_checkpoint(root / "hybrid_vb/checkpoints/vb_i_all_noisy.pt")
    ex = root / "examples"
    groups = [("a", [_short(ex / "students_noisy.npz", 6)]),
              ("b", [_short(ex / "eth_noisy.npz", 5), _short(ex / "hotel_ideal.npz", 5)])]
    base = SmootherConfig.from_dict(calib["smoother"])
    trials = [SmootherConfig(**{**base.to_dict(), "feedback": f, "drift_sigma": None})
              for f in ("refined", "network")]
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(4)  # what a fresh machine may give the test process
    try:
        serial = list(candidate_metrics(model, groups, trials, False, jobs=1))
        assert torch.get_num_threads() == 4  # restored
    finally:
        torch.set_num_threads(threads)
    forked = list(candidate_metrics(model, groups, trials, False, jobs=2))
    assert len(serial) == len(forked) == 2 and all(len(x) == 2 for x in forked)
    for a, b in zip(serial, forked):
        for ma, mb in zip(a, b):
            for k in ("dx", "dt", "dr", "dx_rel"):
                assert ma[k] == pytest.approx(mb[k], rel=1e-9, abs=1e-12)
    # the trials differ, so the comparison is not of one number with itself
    assert serial[0][0]["dx"] != serial[1][0]["dx"]


@pytest.mark.parametrize("rho", [0.0, 0.4, 0.8])
def test_within_frame_correlation_recovers_equicorrelated_errors(rho):
    # per frame N errors e_i = L_i (sqrt(rho) c + sqrt(1 - rho) d_i): whitened, they are
    # equicorrelated with rho whatever each track's own covariance
    rng = np.random.default_rng(1)
    acc = [0.0, 0.0]
    for _ in range(3000):
        n = int(rng.integers(2, 9))
        A = rng.normal(0, 1, (n, 2, 2))
        cov = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(2)
        z = np.sqrt(rho) * rng.normal(0, 1, 2) + np.sqrt(1 - rho) * rng.normal(0, 1, (n, 2))
        err = (np.linalg.cholesky(cov) @ z[..., None])[..., 0] * 3.0  # any common scale
        C._add_correlation(acc, err, cov * 9.0)
    assert acc[0] / acc[1] == pytest.approx(rho, abs=0.03)


def test_choose_correlation_measures_and_picks_by_the_worst_camera():
    from pathlib import Path

    from hybrid_vb.model.checkpoint import load_checkpoint

    root = Path(__file__).resolve().parents[1]
    model, _, calib, _ = load_checkpoint(root / "hybrid_vb/checkpoints/vb_i_all_noisy.pt")
    ex = root / "examples"
    groups = [("a", [_short(ex / "students_noisy.npz", 8)]),
              ("b", [_short(ex / "eth_noisy.npz", 6)])]
    base = SmootherConfig.from_dict(calib["smoother"])
    rel, vel, rep = C.choose_correlation(model, groups, base, False, log=lambda m: None)
    rho = rep["measured"]
    assert 0.0 <= rho["rel"] <= 1.0 and 0.0 <= rho["vel"] <= 1.0
    assert [c["kinds"] for c in rep["candidates"]] == [list(k) for k in C.CORRELATION_KINDS]
    scores = [c["worst_ratio"] for c in rep["candidates"]]
    best = rep["candidates"][int(np.argmin(scores))]["kinds"]
    assert rel == (rho["rel"] if "rel" in best else 0.0)
    assert vel == (rho["vel"] if "vel" in best else 0.0)
    assert rep["chosen"]["worst_ratio"] == min(scores)


def test_pixel_residuals_and_accel_skip_false_tracks():
    """Tracked files hold boxes without ground truth (false tracks): the residuals cover only
    the boxes with a person behind them, and nothing turns NaN."""
    cfg = R.RenderConfig(condition="tracked")
    seqs = [s for _, s in zip(range(8), R.render_scene("hotel", "intra", "val", cfg))]
    no_truth = sum(int((s.observed & np.isnan(s.gt_positions[..., 0])).sum()) for s in seqs)
    assert no_truth > 0
    r = C.pixel_residuals(seqs)
    real = sum(int((s.observed & np.isfinite(s.gt_positions[..., 0])).sum()) for s in seqs)
    assert r.shape == (real, 2) and np.isfinite(r).all()
    assert np.isfinite(C.accel_sigma(seqs))


def test_calibration_on_random_cameras(tmp_path, capsys):
    # --cameras K: the val part is rendered with K cameras of a seeded draw (issue "Absolute
    # motion", item 5), which the stored report names; 0 keeps the two fixed ones
    import torch

    from hybrid_vb.calibration import (
        CALIBRATION_CAMERAS,
        calibrate_checkpoint,
        calibration_cameras,
        main,
    )
    from hybrid_vb.data.render import random_cameras
    from hybrid_vb.model import ModelConfig, TrainConfig, load_checkpoint
    from hybrid_vb.model.checkpoint import build_model, save_checkpoint

    fixed = calibration_cameras(0)
    assert [(c.image_width, c.image_height, c.hfov_deg, c.camera_height) for c in fixed] == \
        [tuple(float(x) if i > 1 else x for i, x in enumerate(c)) for c in CALIBRATION_CAMERAS]
    assert calibration_cameras(2, 5) == random_cameras(2, 5) != random_cameras(2, 6)
    torch.manual_seed(0)
    path = tmp_path / "tiny.pt"
    save_checkpoint(path, build_model(ModelConfig()).eval(), TrainConfig(scene="hotel"))
    cam = calibration_cameras(1, 5)[0]
    calib = calibrate_checkpoint(path, 1, log=lambda m: None, cameras=1, camera_seed=5)
    assert calib["cameras"] == ["default camera", f"{cam.image_width}x{cam.image_height} "
                                f"{cam.hfov_deg:.3g} deg {cam.camera_height:.3g} m"]
    assert load_checkpoint(path)[2]["cameras"] == calib["cameras"]
    assert "smoother" in load_checkpoint(path)[2]
    capsys.readouterr()
    # the command says what it chose and that it rewrote the file
    assert main([str(path), "--max-sequences", "1", "--only", "yaw-drift"]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    c = load_checkpoint(path)[2]["smoother"]
    assert last.startswith(f"{path}: chosen pixel {c['pixel_sigma']:.3g} px, feedback "
                           f"{c['feedback']}, camera prior ")
    assert last.endswith("; the calibration's yaw-drift part replaced in the checkpoint (in "
                         f"place; all of it: python scripts/checkpoint_table.py {path})")
    with pytest.raises(SystemExit):
        main([str(path), "--cameras", "-1"])
    assert "--cameras must be >= 0" in capsys.readouterr().err


def test_cli_refuses_bad_values_in_one_line(tmp_path, capsys):
    from hybrid_vb.calibration import main

    ck = tmp_path / "m.pt"  # never read: the values are refused first
    for bad, said in ((["--max-sequences", "-1"],
                       "--max-sequences must be >= 0 (0: all of them), got -1"),
                      (["--camera-seed", "-1", "--cameras", "1"],
                       "--camera-seed must be >= 0, got -1")):
        with pytest.raises(SystemExit) as stop:
            main([str(ck), *bad])
        assert stop.value.code == 2
        err = capsys.readouterr().err
        assert err == f"error: {said} (python -m hybrid_vb.calibration --help)\n", err


def test_every_checkpoint_is_checked_before_any_is_rewritten(tmp_path, capsys):
    # a TransMotion file (or one with no calibration to keep, for --only) was refused only
    # when its turn came, after the files before it were rewritten, and without its name
    import shutil

    import torch

    from hybrid_vb.calibration import main
    from hybrid_vb.estimator import DEFAULT_CHECKPOINT
    from hybrid_vb.model import ModelConfig, TrainConfig
    from hybrid_vb.model.checkpoint import build_model, save_checkpoint

    good = shutil.copy(DEFAULT_CHECKPOINT, tmp_path / "vb.pt")
    before = good.read_bytes()
    tm_cfg = ModelConfig(kind="transmotion")
    torch.manual_seed(0)  # the two models' weights: seeded
    tm = save_checkpoint(tmp_path / "tm.pt", build_model(tm_cfg), TrainConfig(model=tm_cfg))
    bare = save_checkpoint(tmp_path / "bare.pt", build_model(ModelConfig()), TrainConfig())
    for argv, said in (([good, tm, "--max-sequences", "1", "--only", "yaw-drift"],
                        f"{tm}: a TransMotion checkpoint, which estimates no camera; only "
                        "ViewBirdiformer checkpoints drive the smoother"),
                       ([good, bare, "--max-sequences", "1", "--only", "drift"],
                        f"{bare}: no calibration to keep (--only drift); calibrate it fully "
                        "first")):
        assert main([str(x) for x in argv]) == 2
        captured = capsys.readouterr()
        assert captured.err == f"error: {said}\n" and not captured.out
        assert good.read_bytes() == before


def test_a_calibration_that_cannot_be_written_prints_what_it_fitted(tmp_path):
    """A full disk (here a file-size limit, which fails the real write the same way) once gave
    a RuntimeError traceback from torch after the work, the fitted values lost."""
    import json
    import shutil

    from hybrid_vb.estimator import DEFAULT_CHECKPOINT

    ck = tmp_path / "m.pt"
    shutil.copy(DEFAULT_CHECKPOINT, ck)
    before = ck.read_bytes()
    r = run_capped("hybrid_vb.calibration.cli", [ck, "--only", "yaw-drift", "--max-sequences", "1"])
    assert r.returncode == 2, r.stderr
    assert r.stderr == (f"error: {ck}: cannot be written (File too large); the checkpoint is "
                        "unchanged (the calibration fitted is printed above)\n")
    assert ck.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["m.pt"]
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith(f"{ck}: fitted, not saved: ")
    fitted = json.loads(last.split(": fitted, not saved: ", 1)[1])
    assert fitted["smoother"]["yaw_drift_sigma"] > 0 and "smoother_one_step" in fitted


def test_a_check_deep_in_the_work_names_the_checkpoint(tmp_path, capsys):
    # calibration's catch-all printed a bare ValueError ("dictionary update sequence element
    # #0 ...") without the file
    import torch

    from hybrid_vb.calibration.cli import main
    from hybrid_vb.estimator import DEFAULT_CHECKPOINT

    ck = tmp_path / "m.pt"
    blob = torch.load(DEFAULT_CHECKPOINT, weights_only=True)
    blob["calibration"]["smoother"]["window"] = -3  # a value the config takes, the work not
    torch.save(blob, ck)
    rc = main([str(ck), "--only", "yaw-drift", "--max-sequences", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith(f"error: {ck}: ") and err.count("\n") == 1, err
