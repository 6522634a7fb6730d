"""python -m hybrid_vb.score on hand-made results: what it refuses (one line, exit 2, before
anything is written) and how it prints what it cannot compute ("-", never "nan")."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb.metrics import gt_in_first_camera
from hybrid_vb.score import main
from hybrid_vb.sequence import Result, load_sequence, save_result, save_sequence

HOTEL = Path(__file__).resolve().parents[1] / "examples" / "hotel_ideal.npz"


def near_truth(seq, protocol="rollout", covariances=True):
    """A result 0.1 m off the truth in x, with unit covariances (or none: all NaN)."""
    cam, pos = gt_in_first_camera(seq)
    pos = pos + [0.1, 0.0]
    cov = np.tile(np.eye(2), (seq.T, seq.N, 1, 1)) * (1.0 if covariances else np.nan)
    ccov = np.tile(np.eye(3), (seq.T, 1, 1)) * (1.0 if covariances else np.nan)
    extras = {"raw_positions_cov": cov.copy()} if covariances else {}
    return Result(track_ids=seq.track_ids, camera=cam, positions=pos, camera_cov=ccov,
                  positions_cov=cov, raw_camera=cam.copy(), raw_positions=pos.copy(),
                  protocol=protocol, extras=extras)


@pytest.fixture
def run(tmp_path):
    """A sequence folder of two copies of hotel_ideal and their rollout results."""
    seqs, res = tmp_path / "seqs", tmp_path / "res"
    seqs.mkdir()
    for name in ("a", "b"):
        shutil.copy(HOTEL, seqs / f"{name}.npz")
        save_result(near_truth(load_sequence(HOTEL)), res / f"{name}.result.npz")
    return seqs, res


def one_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_json_never_overwrites_what_score_reads(run, capsys):
    seqs, res = run
    for target in (res / "a.result.npz", seqs / "a.npz"):
        before = target.read_bytes()
        assert main([str(seqs / "a.npz"), str(res / "a.result.npz"), "--json", str(target)]) == 2
        assert "would overwrite" in one_error(capsys)
        assert target.read_bytes() == before
    # a file of a folder read, too
    assert main([str(seqs), str(res), "--json", str(res / "b.result.npz")]) == 2
    assert f"a file of the results read {res}" in one_error(capsys)
    assert capsys.readouterr().out == ""  # refused before the table


def test_json_a_folder_is_one_line(run, tmp_path, capsys):
    seqs, res = run
    (tmp_path / "out").mkdir()
    assert main([str(seqs), str(res), "--json", str(tmp_path / "out")]) == 2
    assert one_error(capsys) == (f"error: --json {tmp_path / 'out'}: is a folder; give a file "
                                 "name (FILE.json)\n")
    assert main([str(seqs), str(res), "--json", str(tmp_path / "s.json")]) == 0
    assert (tmp_path / "s.json").is_file()


def test_one_step_and_rollout_results_do_not_pool(run, capsys):
    seqs, res = run
    save_result(near_truth(load_sequence(HOTEL), "one-step"), res / "b.result.npz")
    assert main([str(seqs), str(res)]) == 2
    assert one_error(capsys) == (f"error: {res / 'b.result.npz'}: a one-step result, but "
                                 f"{res / 'a.result.npz'} is a rollout one: score each protocol "
                                 "on its own\n")
    # a baseline of the other protocol would be compared across protocols as well
    base = res.parent / "base"
    shutil.copytree(res, base)
    save_result(near_truth(load_sequence(HOTEL)), res / "b.result.npz")
    assert main([str(seqs), str(res), "--baseline", str(base)]) == 2
    assert "a one-step result, but" in one_error(capsys)


def test_what_cannot_be_computed_is_a_dash(run, tmp_path, capsys):
    seqs, res = run
    seq = load_sequence(HOTEL)
    save_result(near_truth(seq, covariances=False), tmp_path / "nocov.npz")
    assert main([str(HOTEL), str(tmp_path / "nocov.npz")]) == 0
    out = capsys.readouterr().out
    assert "nan" not in out
    assert "| refined | 0.100 | " in out and out.count("| - | - | - | - |") == 2
    # no true position at all: dx and dx_rel have nothing to average, nor their ratio
    blind = seq.gt_positions.copy()
    blind[:] = np.nan
    save_sequence(type(seq)(**{**seq.__dict__, "gt_positions": blind}), tmp_path / "blind.npz")
    assert main([str(tmp_path / "blind.npz"), str(res / "a.result.npz")]) == 0
    out = capsys.readouterr().out
    assert "nan" not in out and "| refined | - | - | " in out and "dx -, dt " in out


def test_observed_entries_without_an_estimate_are_counted(run, tmp_path, capsys):
    """A result that leaves its worst entries unestimated gets a lower dx; score says how
    many observed entries each row leaves out, and warns for the row that does."""
    seq = load_sequence(HOTEL)
    res = near_truth(seq)
    _, pos = gt_in_first_camera(seq)
    scored = seq.observed & np.isfinite(pos[..., 0])
    gone = np.argwhere(scored)[::4]
    res.positions[tuple(gone.T)] = np.nan
    res.positions_cov[tuple(gone.T)] = np.nan
    save_result(res, tmp_path / "gaps.npz")
    assert main([str(HOTEL), str(tmp_path / "gaps.npz")]) == 0
    out, err = capsys.readouterr()
    n, k = int(scored.sum()), len(gone)
    assert (f"observed entries with ground truth: {n}; without an estimate: network alone "
            f"(raw_*) 0, refined {k}\n") in out
    assert err.count("\n") == 1 and err.startswith(
        f"warning: refined: {k} of {n} observed entries have no estimate: its dx, dx_rel and "
        f"in95 are over the other {n - k} only")
    # a complete result: the count is there, 0, and no warning
    assert main([str(HOTEL), str(run[1] / "a.result.npz")]) == 0
    out, err = capsys.readouterr()
    assert "without an estimate: network alone (raw_*) 0, refined 0\n" in out and err == ""


def test_a_covariance_that_is_not_positive_definite_counts_outside(run, tmp_path, capsys):
    """Covariances made unusable (negative definite) where the estimate is off: in95 counts
    those entries outside their 95 % region (it left them out, and printed 1.000)."""
    seq = load_sequence(HOTEL)
    res = near_truth(seq)  # 0.1 m off, unit covariances: every NEES 0.01, inside
    _, pos = gt_in_first_camera(seq)
    scored = seq.observed & np.isfinite(pos[..., 0])
    bad = np.argwhere(scored)[::2]
    res.positions_cov[tuple(bad.T)] = -1e-4 * np.eye(2)
    save_result(res, tmp_path / "nonpd.npz")
    assert main([str(HOTEL), str(tmp_path / "nonpd.npz")]) == 0
    out, err = capsys.readouterr()
    n, k = int(scored.sum()), len(bad)
    assert f"| refined | 0.100 | 0.100 | 0.0000 | 0.000 | {1 - k / n:.3f} | 0.01 |" in out
    assert (f"estimated with a covariance that is not finite positive definite (outside its "
            f"95 % region in in95): network alone (raw_*) 0, refined {k}\n") in out
    assert err == (f"warning: refined: {k} of {n} estimated positions have a covariance that "
                   "is not finite positive definite: in95 counts them outside their 95 % "
                   "region (NEES mean leaves them out)\n")


@pytest.mark.parametrize("key", ["camera", "raw_camera"])
def test_a_result_not_in_the_first_cameras_frame_is_refused(run, tmp_path, capsys, key):
    """FORMAT.md: camera[0] is the identity. A result left in the dataset's world frame was
    scored metres off with no word; it is refused in one line naming the key."""
    seq = load_sequence(HOTEL)
    res = near_truth(seq)
    assert np.abs(seq.gt_camera[0]).max() > 1
    setattr(res, key, seq.gt_camera.copy())  # the dataset's world frame
    if key == "camera":
        res.positions = seq.gt_positions.copy()
    save_result(res, tmp_path / "world.npz")
    assert main([str(HOTEL), str(tmp_path / "world.npz")]) == 2
    err = one_error(capsys)
    assert err.startswith(f"error: {tmp_path / 'world.npz'}: key '{key}': {key}[0] is [")
    assert err.endswith("not the identity [0, 0, 0]: a result is in the first camera's frame "
                        "(FORMAT.md; move it there with T[0]^-1)\n")
    assert capsys.readouterr().out == ""
    # a baseline in another frame is refused as well, naming it
    seqs, good = run
    shutil.copy(tmp_path / "world.npz", tmp_path / "a.result.npz")
    assert main([str(seqs / "a.npz"), str(good / "a.result.npz"), "--baseline",
                 str(tmp_path / "a.result.npz")]) == 2
    assert one_error(capsys).startswith(f"error: {tmp_path / 'a.result.npz'}: key '{key}'")
    # within 1e-6 of the identity is the identity
    res = near_truth(seq)
    res.camera[0] = [1e-7, -1e-7, 1e-7]
    save_result(res, tmp_path / "near.npz")
    assert main([str(HOTEL), str(tmp_path / "near.npz")]) == 0
