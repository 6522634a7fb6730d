"""metrics.py on cases with known answers."""

import numpy as np
import pytest

from hybrid_vb import geometry as geo
from hybrid_vb.data import render as R
from hybrid_vb.metrics import (
    ErrorTerms,
    error_terms,
    gt_in_first_camera,
    position_nees,
    ratio_interval,
    summarize,
)


@pytest.fixture(scope="module")
def seq():
    for s in R.render_scene("students", "intra", "test", R.RenderConfig()):
        if s.N > 3 and s.observed.sum() > 30:
            return s


def test_exact_estimate_gives_zero(seq):
    cam, pos = gt_in_first_camera(seq)
    np.testing.assert_allclose(cam[0], 0, atol=1e-12)
    for protocol in ("rollout", "one-step"):
        m = summarize(error_terms(seq, cam, pos, protocol))
        for k in ("dx", "dx_rel", "dt", "dr"):
            assert m[k] == pytest.approx(0, abs=1e-12), k
        assert m["n_missing"] == 0 and m["n_observed"] == seq.observed.sum()


def test_constant_offset_gives_that_offset(seq):
    cam, pos = gt_in_first_camera(seq)
    off = np.array([0.3, -0.4])
    m = summarize(error_terms(seq, cam, pos + off, "rollout"))
    assert m["dx"] == pytest.approx(0.5, abs=1e-12)
    cam2 = cam.copy()
    cam2[:, :2] += off
    m = summarize(error_terms(seq, cam2, pos, "rollout"))
    assert m["dt"] == pytest.approx(0.5, abs=1e-12)
    assert m["dr"] == pytest.approx(0.0, abs=1e-12)
    cam3 = cam.copy()
    cam3[1:, 2] = geo.wrap_angle(cam3[1:, 2] + 0.05)  # every yaw off by 0.05 rad
    assert summarize(error_terms(seq, cam3, pos, "one-step"))["dr"] == pytest.approx(0.05)
    # rollout dr measures ego-motion rotation: a constant yaw offset after frame 0 shows once
    r = error_terms(seq, cam3, pos, "rollout")
    assert r.dr[0] == pytest.approx(0.05) and np.allclose(r.dr[1:], 0, atol=1e-12)


def test_one_step_with_gt_pose_makes_dx_rel_equal_dx(seq):
    rng = np.random.default_rng(1)
    cam, pos = gt_in_first_camera(seq)
    est = pos + rng.normal(0, 0.2, pos.shape)
    est_cam = cam + rng.normal(0, 0.1, cam.shape)  # the estimate's own poses do not matter
    terms = error_terms(seq, est_cam, est, "one-step")
    obs = seq.observed
    per_frame_dx = np.linalg.norm(est - pos, axis=-1)
    np.testing.assert_allclose(terms.dx_rel, per_frame_dx[1:][obs[1:]], atol=1e-12)
    # and rollout dx_rel uses the estimated poses: differs
    assert not np.allclose(error_terms(seq, est_cam, est, "rollout").dx_rel, terms.dx_rel)


def test_world_frame_invariance(seq):
    """Moving the whole ground truth rigidly changes nothing (estimator frame = camera 0)."""
    cam, pos = gt_in_first_camera(seq)
    rng = np.random.default_rng(2)
    est = pos + rng.normal(0, 0.1, pos.shape)
    a = summarize(error_terms(seq, cam, est, "rollout"))
    G = np.array([3.0, -7.0, 1.1])
    moved = type(seq)(**{**seq.__dict__})
    moved.gt_camera = geo.pose_compose(G[None], seq.gt_camera)
    moved.gt_positions = geo.transform_from(G, seq.gt_positions)
    b = summarize(error_terms(moved, cam, est, "rollout"))
    for k in ("dx", "dx_rel", "dt", "dr"):
        assert a[k] == pytest.approx(b[k], abs=1e-9)


def test_nees_closed_form(seq):
    cam, pos = gt_in_first_camera(seq)
    sigma = 0.2
    e = np.zeros_like(pos)
    e[..., 0] = 0.1
    e[..., 1] = 0.3  # |e|^2 / sigma^2 = 0.1 / 0.04 = 2.5 everywhere
    cov = np.broadcast_to(np.eye(2) * sigma**2, pos.shape + (2,)).copy()
    terms = error_terms(seq, cam, pos + e, "rollout", positions_cov=cov)
    np.testing.assert_allclose(terms.nees, 2.5)
    assert summarize(terms)["in95"] == 1.0
    cov2 = cov.copy()
    cov2[..., 1, 1] = 0.001  # NEES = 0.25 + 90 > 5.991
    assert summarize(error_terms(seq, cam, pos + e, "rollout", positions_cov=cov2))["in95"] == 0


def test_nees_and_in95_with_a_correlated_covariance(seq):
    """A correlated per-entry covariance C = L L^T: errors e = L w, so e^T C^-1 e = |w|^2
    exactly (the known NEES); w ~ N(0, I) makes e ~ N(0, C), and in95 must be 0.95 within a
    binomial tolerance (4 standard deviations over the pooled entries)."""
    cam, pos = gt_in_first_camera(seq)
    rng = np.random.default_rng(5)
    use = seq.observed & np.isfinite(pos[..., 0])
    # a hand-made error: whitened (1, -2), NEES 5, for a covariance with a cross term
    L = np.array([[0.3, 0.0], [0.2, 0.1]])
    C = L @ L.T
    np.testing.assert_allclose(position_nees((L @ [1.0, -2.0])[None], C[None], np.ones(1, bool)),
                               [5.0], rtol=1e-12)
    draws, total = [], 0
    for _ in range(200):
        Ls = np.linalg.cholesky(np.broadcast_to(C, pos.shape + (2,)) * rng.uniform(
            0.5, 2.0, pos.shape[:2])[..., None, None])  # a different scale per entry
        w = rng.standard_normal(pos.shape)
        e = (Ls @ w[..., None])[..., 0]
        terms = error_terms(seq, cam, pos + e, "rollout", positions_cov=Ls @ Ls.swapaxes(-1, -2))
        np.testing.assert_allclose(terms.nees, np.sum(w * w, axis=-1)[use], rtol=1e-9)
        draws.append(terms)
        total += int(use.sum())
    m = summarize(draws)
    tol = 4 * np.sqrt(0.95 * 0.05 / total)
    assert total > 5000 and m["in95"] == pytest.approx(0.95, abs=tol)
    assert m["nees_mean"] == pytest.approx(2.0, abs=4 * 2 / np.sqrt(total))  # chi2(2): var 4


def test_pooling_is_over_entries(seq):
    cam, pos = gt_in_first_camera(seq)
    t1 = error_terms(seq, cam, pos + [0.1, 0], "rollout")
    t2 = error_terms(seq, cam, pos + [0.3, 0], "rollout")
    assert summarize([t1, t2])["dx"] == pytest.approx(0.2)
    assert summarize([t1, t2])["n_sequences"] == 2


def test_missing_estimates_are_counted(seq):
    cam, pos = gt_in_first_camera(seq)
    est = pos.copy()
    t, n = np.argwhere(seq.observed)[0]
    est[t, n] = np.nan
    m = summarize(error_terms(seq, cam, est, "rollout"))
    assert m["n_missing"] == 1 and m["dx"] == 0


def test_a_covariance_that_is_not_positive_definite_is_outside_its_region(seq):
    """An estimated position whose covariance is NaN, zero or negative definite has no 95 %
    region: NEES inf, counted outside in in95 (and in n_bad_cov), not dropped (dropping them
    let a result make in95 1.0 by spoiling the covariances of its worst entries); the camera
    likewise. A covariance that is NaN throughout is none at all: no NEES."""
    cam, pos = gt_in_first_camera(seq)
    use = seq.observed & np.isfinite(pos[..., 0])
    cov = np.tile(np.eye(2), pos.shape[:2] + (1, 1))
    bad = np.argwhere(use)[::3]  # a third of the scored entries, each one way of being unusable
    for i, (t, n) in enumerate(bad):
        cov[t, n] = (np.nan * np.eye(2), np.zeros((2, 2)), -1e-4 * np.eye(2))[i % 3]
    ccov = np.tile(np.eye(3), (seq.T, 1, 1))
    ccov[2] = -np.eye(3)
    ccov[4, 2, 2] = np.nan  # the yaw block only
    terms = error_terms(seq, cam, pos, "rollout", cov, ccov)  # exact: NEES 0 where PD
    assert terms.nees.size == use.sum() and terms.n_bad_cov == len(bad)
    assert np.isinf(terms.nees).sum() == len(bad)
    m = summarize(terms)
    assert m["in95"] == pytest.approx(1 - len(bad) / use.sum())
    assert m["nees_mean"] == 0 and m["n_bad_cov"] == len(bad)
    assert m["n_bad_camera_cov"] == 2
    assert m["camera_in95"] == pytest.approx(1 - 1 / (seq.T - 1))
    assert m["yaw_in95"] == pytest.approx(1 - 2 / (seq.T - 1))
    none = summarize(error_terms(seq, cam, pos, "rollout", np.full_like(cov, np.nan),
                                 np.full_like(ccov, np.nan)))
    assert np.isnan(none["in95"]) and np.isnan(none["camera_in95"]) and none["n_bad_cov"] == 0


def _with_false_track(seq, frames):
    """``seq`` plus one column observed at ``frames`` with no ground truth (a false track)."""
    from dataclasses import replace

    T, N = seq.T, seq.N
    boxes = np.concatenate([seq.boxes, np.full((T, 1, 4), np.nan)], axis=1)
    boxes[frames, N] = [600.0, 300.0, 640.0, 420.0]
    gt = np.concatenate([seq.gt_positions, np.full((T, 1, 2), np.nan)], axis=1)
    return replace(seq, boxes=boxes, gt_positions=gt,
                   track_ids=np.r_[seq.track_ids, seq.track_ids.max() + 1])


@pytest.mark.parametrize("frames", [[3], [0, 1, 2, 5]])
def test_false_track_entries_are_left_out(seq, frames):
    rng = np.random.default_rng(4)
    cam, pos = gt_in_first_camera(seq)
    est = pos + rng.normal(0, 0.3, pos.shape)
    cov = np.tile(np.eye(2) * 0.1, seq.boxes.shape[:2] + (1, 1))
    fseq = _with_false_track(seq, frames)
    T = seq.T
    for false_est in (np.full((T, 1, 2), 7.0), np.full((T, 1, 2), np.nan)):
        est2 = np.concatenate([est, false_est], axis=1)
        cov2 = np.concatenate([cov, np.tile(np.eye(2), (T, 1, 1, 1))], axis=1)
        for protocol in ("rollout", "one-step"):
            a = error_terms(seq, cam, est, protocol, cov)
            b = error_terms(fseq, cam, est2, protocol, cov2)
            for k in ("dx", "dx_rel", "dt", "dr", "nees"):
                np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
            assert b.n_missing == a.n_missing  # a false track's entry is not a missing one
            assert b.n_no_truth == len(frames) and a.n_no_truth == 0
            assert b.n_observed == a.n_observed + len(frames)
            ma, mb = summarize(a), summarize(b)
            assert ma["dx"] == mb["dx"] and mb["n_no_truth"] == len(frames)


def _terms(rng, scale, n):
    v = np.abs(rng.normal(1.0, 0.5, n)) * scale
    return ErrorTerms(dx=v, dx_rel=v, dt=v[: max(1, n // 2)], dr=v)


def test_ratio_interval_paired_bootstrap():
    rng = np.random.default_rng(0)
    b = [_terms(rng, 1.0, int(n)) for n in rng.integers(3, 40, 30)]
    # the same errors doubled: ratio 2 whichever sequences are drawn
    a = [ErrorTerms(dx=2 * t.dx, dx_rel=t.dx_rel, dt=2 * t.dt, dr=t.dr) for t in b]
    for key in ("dx", "dt"):
        r, lo, hi = ratio_interval(a, b, key)
        assert r == pytest.approx(2.0) and lo == pytest.approx(2.0) and hi == pytest.approx(2.0)
    # sequence-dependent gains: the point is the pooled ratio and lies inside its interval,
    # the interval is seeded and narrows with four times the sequences
    c = [ErrorTerms(dx=t.dx * f, dx_rel=t.dx_rel, dt=t.dt * f, dr=t.dr)
         for t, f in zip(b, rng.uniform(0.6, 1.2, len(b)))]
    r, lo, hi = ratio_interval(c, b, "dx")
    assert r == pytest.approx(summarize(c)["dx"] / summarize(b)["dx"])
    assert lo < r < hi
    assert ratio_interval(c, b, "dx") == (r, lo, hi)
    r4, lo4, hi4 = ratio_interval(c * 4, b * 4, "dx")
    assert r4 == pytest.approx(r) and hi4 - lo4 < 0.7 * (hi - lo)
    with pytest.raises(ValueError):
        ratio_interval(c[:3], b, "dx")


def test_per_sequence_view_against_a_direct_count():
    from hybrid_vb.metrics import per_sequence

    rng = np.random.default_rng(3)
    b = [_terms(rng, 1.0, int(n)) for n in rng.integers(3, 40, 21)]
    f = rng.uniform(0.6, 1.3, len(b))
    a = [ErrorTerms(dx=t.dx * g, dx_rel=t.dx_rel, dt=t.dt * g, dr=t.dr) for t, g in zip(b, f)]
    a[4] = ErrorTerms(dx=a[4].dx * 50, dx_rel=a[4].dx_rel, dt=a[4].dt, dr=a[4].dr)  # diverged
    b.append(ErrorTerms(dx=np.zeros(0), dx_rel=np.zeros(0), dt=np.ones(2), dr=np.ones(2)))
    a.append(b[-1])  # no positions in it: not compared on dx
    q = per_sequence(a, b, "dx")
    assert q["n"] == 21 and q["a_below"] == int(np.sum(np.delete(f, 4) < 1))
    assert q["median_b"] == pytest.approx(np.median([t.dx.mean() for t in b[:21]]))
    assert q["median_a"] == pytest.approx(np.median([t.dx.mean() for t in a[:21]]))
    keep = [i for i in range(21) if i != 4]
    pooled = (np.concatenate([a[i].dx for i in keep]).mean()
              / np.concatenate([b[i].dx for i in keep]).mean())
    assert q["ratio_without_worst"] == pytest.approx(pooled)
    assert np.isnan(per_sequence(a[:1], b[:1], "dx")["ratio_without_worst"])
    with pytest.raises(ValueError):
        per_sequence(a[:3], b, "dx")


def test_camera_nees_splits_position_and_yaw(seq):
    """The camera's NEES: its position block (2 dof, from t = 1) and its yaw (1 dof), each
    against a closed form; errors drawn with the stated covariance fall inside 95 % of the
    time; a cross term between position and yaw does not enter either."""
    cam, pos = gt_in_first_camera(seq)
    T = cam.shape[0]
    cov = np.zeros((T, 3, 3))
    cov[:] = np.diag([0.04, 0.09, 0.01])
    cov[:, 0, 2] = cov[:, 2, 0] = 0.015  # correlated with yaw: ignored by both blocks
    est = cam.copy()
    est[:, 0] += 0.2  # 0.04 / 0.04 = 1
    est[:, 1] -= 0.6  # 0.36 / 0.09 = 4
    est[:, 2] = geo.wrap_angle(est[:, 2] + 0.3)  # 0.09 / 0.01 = 9
    terms = error_terms(seq, est, pos, "rollout", camera_cov=cov)
    assert terms.camera_nees.shape == (T - 1,) and terms.yaw_nees.shape == (T - 1,)
    np.testing.assert_allclose(terms.camera_nees, 5.0)
    np.testing.assert_allclose(terms.yaw_nees, 9.0)
    m = summarize(terms)
    assert m["camera_in95"] == 1.0 and m["yaw_in95"] == 0.0
    rng = np.random.default_rng(11)
    C = np.array([[0.05, 0.01, 0.002], [0.01, 0.02, 0.0], [0.002, 0.0, 0.004]])
    draws = []
    for _ in range(60):
        e = rng.multivariate_normal(np.zeros(3), C, size=T)
        est = cam + e
        est[:, 2] = geo.wrap_angle(est[:, 2])
        draws.append(error_terms(seq, est, pos, "rollout",
                                 camera_cov=np.broadcast_to(C, (T, 3, 3)).copy()))
    m = summarize(draws)
    assert m["camera_in95"] == pytest.approx(0.95, abs=0.015)
    assert m["yaw_in95"] == pytest.approx(0.95, abs=0.015)
