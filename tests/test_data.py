"""Renderer, splits, image states and the data CLI."""

import shutil
import subprocess
import sys
from pathlib import Path

import gtsam
import numpy as np
import pytest

from hybrid_vb import geometry as geo
from hybrid_vb.data import render as R
from hybrid_vb.data.cli import main as data_main
from hybrid_vb.data.eth_ucy import load_scene
from hybrid_vb.data.splits import part_interval
from hybrid_vb.data.states import KalmanConfig, image_states
from hybrid_vb.errors import ConfigError
from hybrid_vb.sequence import load_result, load_sequence, save_sequence

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def first_sequences(scene="hotel", condition="ideal", part="test", n=5, **cam):
    cfg = R.RenderConfig(camera=R.CameraConfig(**cam), condition=condition)
    out = []
    for seq in R.render_scene(scene, "intra", part, cfg, seed=3):
        if seq.N == 0:
            continue
        out.append(seq)
        if len(out) == n:
            break
    return out


def independent_box_centres(seq):
    """FORMAT.md, written out again with gtsam.Pose2: centre = projection of [x, y, h/2]."""
    fx, fy = seq.intrinsics[0, 0], seq.intrinsics[1, 1]
    cx, cy = seq.intrinsics[0, 2], seq.intrinsics[1, 2]
    out = np.full((seq.T, seq.N, 2), np.nan)
    for t in range(seq.T):
        pose = gtsam.Pose2(*seq.gt_camera[t])
        for n in range(seq.N):
            if not np.isfinite(seq.gt_positions[t, n, 0]):
                continue
            a, b = pose.transformTo(seq.gt_positions[t, n])
            X, Y, Z = -b, seq.camera_height - seq.pedestrian_height / 2, a
            out[t, n] = [fx * X / Z + cx, fy * Y / Z + cy]
    return out


@pytest.mark.parametrize("scene", ["hotel", "students"])
def test_ideal_boxes_match_independent_renderer(scene):
    for seq in first_sequences(scene):
        obs = seq.observed
        assert obs.any()
        c = geo.box_centre(seq.boxes)
        np.testing.assert_allclose(c[obs], independent_box_centres(seq)[obs], atol=1e-6)


def test_ideal_round_trip_backprojection_exact():
    for seq in first_sequences("eth"):
        obs = seq.observed
        rel = geo.backproject_box_centre(geo.box_centre(seq.boxes), seq.pedestrian_height,
                                         seq.camera_height, seq.intrinsics)
        world = geo.transform_from(seq.gt_camera[:, None, :], rel)
        assert np.max(np.abs(world[obs] - seq.gt_positions[obs])) < 1e-9
        foot = geo.backproject_foot(seq.boxes, seq.camera_height, seq.intrinsics)
        world = geo.transform_from(seq.gt_camera[:, None, :], foot)
        assert np.max(np.abs(world[obs] - seq.gt_positions[obs])) < 1e-9


def test_visibility_rule_and_camera():
    for seq in first_sequences("students", n=3):
        obs = seq.observed
        rel = geo.transform_to(seq.gt_camera[:, None, :], seq.gt_positions)
        c = geo.box_centre(seq.boxes)
        W, H = seq.image_size
        assert np.all(rel[obs][:, 0] > 0.5)
        assert np.all((c[obs] >= 0).all(-1) & (c[obs][:, 0] < W) & (c[obs][:, 1] < H))
        # every present-in-front-inside pedestrian is observed in ideal
        with np.errstate(invalid="ignore", divide="ignore"):
            cc = geo.project_half_height(rel, seq.pedestrian_height, seq.camera_height,
                                         seq.intrinsics)
        vis = (np.isfinite(rel[..., 0]) & (rel[..., 0] > 0.5) & (cc[..., 0] >= 0)
               & (cc[..., 0] < W) & (cc[..., 1] >= 0) & (cc[..., 1] < H))
        np.testing.assert_array_equal(vis, obs)
        np.testing.assert_allclose(seq.intrinsics[0, 0], 640 / np.tan(np.radians(60)))
        assert seq.T >= 8 and seq.camera_height == 1.6


def test_camera_heading_follows_walking_direction():
    seq = first_sequences("hotel", n=1)[0]
    traj = load_scene("hotel")
    col = int(np.flatnonzero(traj.ped_ids == seq.observer_id)[0])
    i0 = int(np.flatnonzero(traj.frame_ids == seq.frame_ids[0])[0])
    pos = traj.positions[i0:i0 + seq.T, col]
    np.testing.assert_allclose(seq.gt_camera[:, :2], pos)
    disp = pos[-1] - pos[0]
    assert np.cos(np.arctan2(disp[1], disp[0]) - seq.gt_camera[:, 2]).mean() > 0.7


def test_heading_held_while_standing():
    pos = np.array([[0, 0], [0.4, 0], [0.8, 0], [0.8, 0], [0.8, 0], [0.8, 0], [0.8, 0.4],
                    [0.8, 0.8], [0.8, 1.2]], float)
    yaw = R.observer_headings(pos, 0.4, 1, 0.2)
    assert yaw[0] == pytest.approx(0) and yaw[4] == pytest.approx(0)
    assert yaw[-1] == pytest.approx(np.pi / 2)


def test_camera_turns_no_faster_than_the_yaw_rate_limit():
    pos = np.array([[0.0, 0], [0.5, 0], [1.0, 0], [0.5, 0], [0.0, 0], [-0.5, 0], [-1.0, 0]])
    free = R.observer_headings(pos, 0.4, 1, 0.2)
    limited = R.observer_headings(pos, 0.4, 1, 0.2, max_yaw_rate=2.0)
    assert np.abs(np.diff(np.unwrap(free))).max() > 3.0  # it would spin around at once
    assert np.abs(np.diff(np.unwrap(limited))).max() <= 0.8 + 1e-12
    for seq in first_sequences("students", n=20):
        d = np.abs(np.angle(np.exp(1j * np.diff(seq.gt_camera[:, 2]))))
        assert d.max() <= 2.0 * seq.dt + 1e-9
        assert float(seq.extras["render_max_yaw_rate"]) == 2.0


def test_noisy_condition_and_parameters_stored():
    ideal = first_sequences("students", "ideal", n=20)
    noisy = first_sequences("students", "noisy", n=20)
    for a, b in zip(ideal, noisy):
        assert a.observer_id == b.observer_id
        h = b.extras["gt_heights"]
        assert np.all(np.abs(h - 1.7) < 0.5) and h.std() > 0
        assert float(b.extras["render_box_noise_px"]) == 1.0
        assert str(b.extras["render_condition"]) == "noisy"
        assert int(b.extras["render_seed"]) == 3
    # 5 % of boxes missed (true heights also move a few box centres across the image border)
    ratio = 1 - sum(b.observed.sum() for b in noisy) / sum(a.observed.sum() for a in ideal)
    assert 0.02 < ratio < 0.10


def test_same_seed_same_bytes_other_seed_differs(tmp_path):
    args = ["build", "--scene", "students", "--condition", "noisy", "--split", "intra",
            "--part", "val", "--quiet"]
    for d, seed in (("a", "1"), ("b", "1"), ("c", "2")):
        assert data_main(args + ["--out", str(tmp_path / d), "--seed", seed]) == 0
    fa = sorted((tmp_path / "a").glob("*.npz"))
    assert fa
    for f in fa:
        assert f.read_bytes() == (tmp_path / "b" / f.name).read_bytes()
    assert any(f.read_bytes() != (tmp_path / "c" / f.name).read_bytes() for f in fa)


@pytest.mark.parametrize("scene", ["hotel", "eth", "students"])
def test_intra_parts_disjoint_in_time(scene):
    traj = load_scene(scene)
    F = traj.positions.shape[0]
    iv = {p: part_interval(scene, "intra", p, F) for p in ("train", "val", "test")}
    assert iv["train"][1] == iv["val"][0] and iv["val"][1] == iv["test"][0]
    assert iv["train"][0] == 0 and iv["test"][1] == F
    cfg = R.RenderConfig()
    frames = {}
    for p in iv:
        fids = set()
        for seq in R.render_scene(scene, "intra", p, cfg):
            lo, hi = iv[p]
            assert traj.frame_ids[lo] <= seq.frame_ids[0] and seq.frame_ids[-1] <= \
                traj.frame_ids[hi - 1]
            fids.update(seq.frame_ids.tolist())
        frames[p] = fids
    assert not frames["train"] & frames["val"]
    assert not frames["train"] & frames["test"] and not frames["val"] & frames["test"]


def test_cross_train_val_disjoint_and_held_out_refused():
    F = load_scene("eth").positions.shape[0]
    tr, va = part_interval("eth", "cross", "train", F), part_interval("eth", "cross", "val", F)
    assert tr[1] == va[0]
    assert part_interval("hotel", "cross", "test", 100) == (0, 100)
    for scene in ("zara1", "students001", "uni_examples"):
        for part in ("train", "val"):
            with pytest.raises(ConfigError, match="held out"):
                part_interval(scene, "intra", part, 100)
        assert part_interval(scene, "cross", "test", 50) == (0, 50)


def test_image_states_raw_and_smoothed():
    seq = first_sequences("students", "noisy", n=1)[0]
    s = image_states(seq.boxes)
    obs = seq.observed
    np.testing.assert_allclose(s[obs][:, :2], geo.box_centre(seq.boxes)[obs])
    both = obs[1:] & obs[:-1]
    np.testing.assert_allclose(s[1:][both][:, 2:], (geo.box_centre(seq.boxes)[1:] -
                                                   geo.box_centre(seq.boxes)[:-1])[both])
    assert np.isnan(s[0, :, 2]).all()
    sm = image_states(seq.boxes, smooth=True)
    assert np.array_equal(np.isfinite(sm[..., 0]), obs)
    # smoothing a noisy straight constant-velocity track reduces its centre error
    rng = np.random.default_rng(0)
    t = np.arange(40.0)
    truth = np.column_stack([100 + 3 * t, 300 + 0.5 * t])
    boxes = np.zeros((40, 1, 4))
    boxes[:, 0, :2] = truth - 10 + rng.normal(0, 1, (40, 2))
    boxes[:, 0, 2:] = truth + 10 + rng.normal(0, 1, (40, 2))
    raw = image_states(boxes)[:, 0]
    kf = image_states(boxes, smooth=True, kalman=KalmanConfig(accel_std_px=0.3))[:, 0]
    e_raw = np.abs(raw[10:, :2] - truth[10:]).mean()
    e_kf = np.abs(kf[10:, :2] - truth[10:]).mean()
    assert e_kf < 0.8 * e_raw
    assert np.abs(kf[10:, 2] - 3).mean() < np.abs(raw[10:, 2] - 3).mean()


def test_other_camera_renders():
    seqs = first_sequences("students", n=2, image_width=640, image_height=480, hfov_deg=90,
                           camera_height=1.1)
    for seq in seqs:
        assert tuple(seq.image_size) == (640, 480) and seq.camera_height == 1.1
        c = independent_box_centres(seq)
        np.testing.assert_allclose(geo.box_centre(seq.boxes)[seq.observed], c[seq.observed],
                                   atol=1e-6)


def test_cli_build_and_validate(tmp_path, capsys):
    out = tmp_path / "b"
    rc = data_main(["build", "--scene", "hotel", "--condition", "ideal", "--split", "intra",
                    "--part", "val", "--out", str(out), "--quiet"])
    assert rc == 0
    assert "sequences" in capsys.readouterr().out
    files = sorted(out.glob("*.npz"))
    assert files and all(load_sequence(f).T >= 8 for f in files)
    assert data_main(["validate", *map(str, files[:3])]) == 0
    (tmp_path / "junk.npz").write_bytes(b"\x00\x01 junk")
    np.savez(tmp_path / "pickled.npz", boxes=np.array([object()], dtype=object))
    capsys.readouterr()
    rc = data_main(["validate", str(files[0]), str(tmp_path / "junk.npz"),
                    str(tmp_path / "pickled.npz")])
    lines = capsys.readouterr().out.strip().splitlines()
    assert rc == 2 and len(lines) == 3
    assert lines[0].startswith("ok") and "not a .npz" in lines[1] and "pickled" in lines[2]
    (tmp_path / "none").mkdir()  # an empty folder is said and fails the run, as smooth's does
    assert data_main(["validate", str(tmp_path / "none"), str(files[0])]) == 2
    captured = capsys.readouterr()
    lines = captured.out.strip().splitlines()
    assert lines[0] == f"EMPTY {tmp_path / 'none'}: folder holds no .npz file"
    assert lines[1].startswith("ok") and "1 folder without .npz files" in captured.err
    assert data_main(["build", "--scene", "zara1", "--condition", "ideal", "--split", "intra",
                      "--part", "train", "--out", str(tmp_path / "z"), "--quiet"]) == 2


def test_folder_commands_leave_out_the_result_files_smooth_wrote_there(tmp_path, capsys):
    """A folder holding X.npz and the X.result.npz smooth wrote: validate, check-camera and
    upsample read the sequence only, as smooth and score do; a result named is refused."""
    from hybrid_vb.smooth import main as smooth_main

    d = tmp_path / "d"
    d.mkdir()
    shutil.copy(EXAMPLES / "hotel_ideal.npz", d / "hotel_ideal.npz")
    assert smooth_main([str(d / "hotel_ideal.npz"), "--out", str(d / "hotel_ideal.result.npz"),
                        "--quiet"]) == 0
    load_result(d / "hotel_ideal.result.npz")  # a real result, beside its sequence
    capsys.readouterr()
    assert data_main(["validate", str(d)]) == 0
    assert capsys.readouterr().out.strip().splitlines() == [
        f"ok {d / 'hotel_ideal.npz'}: T=30, N=18, 168 boxes"]
    assert data_main(["check-camera", str(d), "--bootstrap", "3"]) == 0
    assert capsys.readouterr().out.startswith("1 file, ")
    assert data_main(["upsample", str(d), "--factor", "2", "--out", str(tmp_path / "up")]) == 0
    assert "wrote 1 sequence at 2x the frame rate" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "up").iterdir()) == ["hotel_ideal.npz"]
    # named as a file, a result is still no sequence
    assert data_main(["validate", str(d / "hotel_ideal.result.npz")]) == 2
    assert "this is a result file" in capsys.readouterr().out


@pytest.mark.parametrize("extra, said", [
    (["--part", "val", "--observer", "100"],
     "--observer 100: never rendered in hotel intra val (100 is in the train part, not this "
     "one)"),
    (["--observer", "99999"],
     "--observer 99999: never rendered in hotel intra train, val, test (99999 is no pedestrian "
     "of hotel)"),
    (["--part", "val", "--observer", "288", "--observer", "99999", "--observer", "292",
      "--min-frames", "15"],
     "--observer 288, 292, 99999: never rendered in hotel intra val (288 has only 12 frames in "
     "val, fewer than --min-frames 15, but is in the train part; 292 has only 12 frames in val, "
     "fewer than --min-frames 15; 99999 is no pedestrian of hotel)"),
])
def test_build_refuses_an_observer_it_would_never_render(tmp_path, capsys, extra, said):
    out = tmp_path / "o"
    assert data_main(["build", "--scene", "hotel", "--condition", "ideal", "--split", "intra",
                      "--out", str(out), "--quiet", *extra]) == 2
    assert capsys.readouterr().err == f"error: {said}\n"
    assert not out.exists()  # refused before any folder was made


def test_build_says_the_folders_it_wrote_to_and_one_sequence_in_the_singular(tmp_path, capsys):
    z = tmp_path / "z"  # zara1 is held out: its one part, test, goes to z/test
    assert data_main(["build", "--scene", "zara1", "--condition", "ideal", "--split", "intra",
                      "--out", str(z), "--quiet", "--observer", "1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("wrote 1 sequence, 28 frames, ") and out.endswith(f" to {z / 'test'}\n")
    assert [p.name for p in z.iterdir()] == ["test"]
    h = tmp_path / "h"
    assert data_main(["build", "--scene", "hotel", "--condition", "ideal", "--split", "intra",
                      "--out", str(h), "--quiet", "--observer", "288"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("wrote 2 sequences, ")
    assert out.endswith(f" to {h / 'train'}, {h / 'val'}, {h / 'test'}\n")


def test_build_into_a_folder_of_another_build_warns_of_the_mix(tmp_path, capsys):
    """The audit's case: seed 0, then seed 1 with --min-frames 15 into the same folder leaves
    16 of seed 0's shorter files beside seed 1's: one warning line, not a refusal."""
    out = tmp_path / "v"
    base = ["build", "--scene", "hotel", "--condition", "noisy", "--split", "intra", "--part",
            "val", "--out", str(out), "--quiet"]
    assert data_main([*base, "--seed", "0"]) == 0
    assert capsys.readouterr().err == ""
    (out / "x.result.npz").write_bytes(b"")  # smooth's results there are no sequence files
    assert data_main([*base, "--seed", "0"]) == 0  # a rerun overwrites the same names
    assert capsys.readouterr().err == ""
    assert data_main([*base, "--seed", "1", "--min-frames", "15"]) == 0
    err = capsys.readouterr().err
    assert err == (f"warning: a folder of mixed builds: {out} holds 16 .npz files this build "
                   "did not write; build into an empty folder to keep builds apart\n")
    short = [f for f in out.glob("*_obs*.npz") if load_sequence(f).T < 15]
    assert len(short) == 16 and len(list(out.glob("*.npz"))) == 35 + 1


def test_cli_module_entry_point_has_help():
    r = subprocess.run([sys.executable, "-m", "hybrid_vb.data", "build", "--help"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "--condition" in r.stdout and "--camera-height" in r.stdout


# --------------------------------------------------------------------------- tracked condition


@pytest.fixture(scope="module")
def tracked_and_noisy():
    """hotel val under tracked and noisy with the same seed, paired by observer piece."""
    def render(cond):
        cfg = R.RenderConfig(condition=cond)
        return {(s.observer_id, int(s.frame_ids[0])): s
                for s in R.render_scene("hotel", "intra", "val", cfg, seed=0)}
    tr, nz = render("tracked"), render("noisy")
    assert tr.keys() == nz.keys()
    return [(tr[k], nz[k]) for k in sorted(tr)]


def test_tracked_files_validate_and_round_trip(tracked_and_noisy, tmp_path):
    for i, (s, _) in enumerate(tracked_and_noisy[:6]):
        path = save_sequence(s, tmp_path / f"{i}.npz")
        back = load_sequence(path)
        np.testing.assert_array_equal(back.boxes, s.boxes)
        np.testing.assert_array_equal(back.gt_positions, s.gt_positions)
        np.testing.assert_array_equal(back.track_ids, s.track_ids)
        np.testing.assert_array_equal(back.extras["gt_identity"], s.extras["gt_identity"])
        assert str(back.extras["render_condition"]) == "tracked"
        assert int(back.extras["tracker_min_hits"]) == 3
        assert float(back.extras["render_false_positive_rate"]) == 0.5
        assert int(back.extras["render_video_factor"]) == 10


def test_tracked_has_false_tracks_fragments_and_consistent_keys(tracked_and_noisy):
    from hybrid_vb.data.tracker import identity_stats

    n_fp = persons = person_tracks = 0
    for s, _ in tracked_and_noisy:
        ident = s.extras["gt_identity"]
        obs = s.observed
        gt_ok = np.isfinite(s.gt_positions[..., 0])
        np.testing.assert_array_equal(ident >= -1, obs)  # -2 exactly where unobserved
        np.testing.assert_array_equal(ident >= 0, obs & gt_ok)  # NaN gt = false positive
        assert not (gt_ok & ~obs).any()
        h = s.extras["gt_box_heights"]
        assert np.isfinite(h[obs]).all() and np.isnan(h[~obs]).all()
        W, H = s.image_size
        fp = s.boxes[ident == -1]
        assert ((fp >= 0) & (fp <= [W, H, W, H])).all()  # clipped to the image
        st = identity_stats(ident)
        n_fp += st["false_positives"]
        persons += st["persons"]
        person_tracks += st["person_tracks"]
    assert n_fp > 0
    assert person_tracks > persons  # some person split over >= 2 track ids


def test_tracked_real_boxes_are_the_noisy_boxes(tracked_and_noisy):
    n_real = n_noisy = 0
    for s, nz in tracked_and_noisy:
        ident = s.extras["gt_identity"]
        col = {int(p): j for j, p in enumerate(nz.track_ids)}
        for t, n in np.argwhere(ident >= 0):
            j = col[int(ident[t, n])]
            np.testing.assert_array_equal(s.boxes[t, n], nz.boxes[t, j])  # bit-identical
            np.testing.assert_array_equal(s.gt_positions[t, n], nz.gt_positions[t, j])
        # one person's box is reported by at most one track per frame
        for t in range(s.T):
            real = ident[t][ident[t] >= 0]
            assert np.unique(real).size == real.size
        n_real += int((ident >= 0).sum())
        n_noisy += int(nz.observed.sum())
        np.testing.assert_array_equal(s.gt_camera, nz.gt_camera)
    # the tracker misses the boxes of tracks not yet confirmed, never invents real ones
    assert 0.7 * n_noisy < n_real <= n_noisy


def test_tracked_deterministic_and_seeded():
    cfg = R.RenderConfig(condition="tracked")
    pieces = lambda seed: [s for _, s in zip(range(4), R.render_scene(  # noqa: E731
        "hotel", "intra", "val", cfg, seed=seed))]
    a, b, c = pieces(0), pieces(0), pieces(1)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.boxes, y.boxes)
        np.testing.assert_array_equal(x.extras["gt_identity"], y.extras["gt_identity"])
    assert any(x.boxes.shape != z.boxes.shape or not np.array_equal(x.boxes, z.boxes,
                                                                    equal_nan=True)
               for x, z in zip(a, c))


def test_tracked_config_checks():
    with pytest.raises(ConfigError, match="video_factor"):
        R.RenderConfig(condition="tracked", video_factor=0)
    with pytest.raises(ConfigError, match="false_positive_depth"):
        R.RenderConfig(condition="tracked", false_positive_depth=(0.1, 5.0))
    assert "tracked" in R.CONDITIONS
    # the tracker_* keys are written under tracked only
    assert "tracker_max_age" not in R.RenderConfig(condition="noisy").to_extras(0)


def test_cli_build_tracked(tmp_path, capsys):
    out = tmp_path / "t"
    assert data_main(["build", "--scene", "hotel", "--condition", "tracked", "--split", "intra",
                      "--part", "val", "--out", str(out), "--quiet"]) == 0
    files = sorted(out.glob("*.npz"))
    assert files and all("_tracked_" in f.name for f in files)
    assert data_main(["validate", str(out)]) == 0


def test_build_clip_boxes_cuts_each_box_at_the_border_as_a_detector_does(tmp_path):
    """``--clip-boxes``: the same files, every box clipped to the image (a near person's box
    cut at the bottom row), the option recorded; without it boxes reach past the border and
    the file has no such key (files made before the option are unchanged)."""
    from hybrid_vb.data.render import clip_to_image

    args = ["build", "--scene", "hotel", "--condition", "noisy", "--split", "intra",
            "--part", "val", "--camera-height", "1.2", "--quiet"]
    assert data_main(args + ["--out", str(tmp_path / "whole")]) == 0
    assert data_main(args + ["--out", str(tmp_path / "clip"), "--clip-boxes"]) == 0
    names = sorted(p.name for p in (tmp_path / "whole").glob("*.npz"))
    assert names == sorted(p.name for p in (tmp_path / "clip").glob("*.npz"))
    past = 0
    for name in names:
        whole = load_sequence(tmp_path / "whole" / name)
        cut = load_sequence(tmp_path / "clip" / name)
        W, H = whole.image_size
        np.testing.assert_array_equal(cut.boxes, clip_to_image(whole.boxes, W, H))
        past += int((whole.boxes[whole.observed][:, 3] > H).sum())
        assert bool(cut.extras["render_clip_to_image"])
        assert "render_clip_to_image" not in whole.extras
    assert past > 50  # a 1.2 m camera sees many people's feet below the frame


@pytest.mark.parametrize("option, said", [
    (["--min-frames", "0"], "--min-frames must be >= 2 (a sequence has 2 frames at least), got 0"),
    (["--camera-height", "-1"], "--camera-height must be a finite number > 0 m, got -1"),
    (["--image-size", "0", "0"], "--image-size must be a width and height > 0 px, got 0 0"),
    (["--min-frames", "1000000"], "--min-frames 1000000: no observer of hotel intra val walks "
     "that long (the longest piece has 51 frames); nothing to write"),
])
def test_build_names_the_option_at_fault_and_writes_nothing(tmp_path, capsys, option, said):
    out = tmp_path / "o"
    assert data_main(["build", "--scene", "hotel", "--condition", "ideal", "--split", "intra",
                      "--part", "val", "--out", str(out), "--quiet", *option]) == 2
    assert capsys.readouterr().err == f"error: {said}\n"
    assert not out.exists()  # not "wrote 0 sequences" into an empty folder
