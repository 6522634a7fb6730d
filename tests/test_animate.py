"""python -m hybrid_vb.animate and smooth --animate: a GIF of every frame, its panels drawn in
the right frames per track (checked against gtsam.Pose2), a fixed layout, frame durations
that keep real time in GIF's 10 ms units, and bad arguments refused in one line."""

import math
import warnings
from dataclasses import replace
from pathlib import Path

import gtsam
import matplotlib
import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.markers import MarkerStyle
from PIL import Image

from hybrid_vb import animate
from hybrid_vb.animate import (
    GIF_MAX_MS,
    MAX_FRAMES,
    MIN_FRAME_MS,
    animate_result,
    describe,
    draw_frame,
    frame_context,
    frame_plan,
    main,
)
from hybrid_vb.animate_draw import MIN_SPAN_M, new_figure
from hybrid_vb.errors import ConfigError
from hybrid_vb.sequence import load_result, load_sequence, save_sequence
from hybrid_vb.smooth import main as smooth

matplotlib.use("Agg")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
T = 9


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    """The first frames of the Students example, its refined result (smooth's, with
    --animate) and the GIF smooth wrote."""
    d = tmp_path_factory.mktemp("animate")
    seq = load_sequence(EXAMPLES / "students_noisy.npz").first_frames(T)
    src = save_sequence(seq, d / "students9.npz")
    out, gif = d / "students9.result.npz", d / "walk.gif"
    assert smooth([str(src), "--out", str(out), "--animate", str(gif), "--quiet"]) == 0
    return seq, src, load_result(out), out, gif


def gif_frames(path):
    """``(frames (F, H, W, 3), durations (F,) ms)`` of a GIF."""
    im = Image.open(path)
    frames, ms = [], []
    for i in range(im.n_frames):
        im.seek(i)
        frames.append(np.asarray(im.convert("RGB")))
        ms.append(im.info["duration"])
    return np.array(frames), np.array(ms)


def test_frame_plan_real_time_and_thinning():
    rows, ms, every = frame_plan(30, 0.4)
    np.testing.assert_array_equal(rows, np.arange(30))
    assert every == 1 and (ms == 400).all()
    # every 4th and the last frame; each shown until the next one drawn, the last until the
    # walk's end (one frame): 4 s for a 4 s walk
    rows, ms, every = frame_plan(10, 0.4, every=4)
    np.testing.assert_array_equal(rows, [0, 4, 8, 9])
    np.testing.assert_array_equal(ms, [1600, 1600, 400, 400])
    rows, ms, every = frame_plan(30, 0.4, 100)  # a step past the walk: the 12 s it lasts
    assert rows.tolist() == [0, 29] and ms.tolist() == [11600, 400] and every == 100
    # 25 fps by default: at most 10 frames a second of walk, every 3rd
    rows, ms, every = frame_plan(150, 0.04)
    assert every == 3 and rows[1] == 3 and rows[-1] == 149 and (ms[:-2] == 120).all()
    rows, ms, every = frame_plan(150, 0.04, every=1)  # asked for: every frame, 40 ms
    assert every == 1 and rows.size == 150 and (ms == 40).all()
    rows, ms, every = frame_plan(100, 0.04, every=1, speed=4.0)  # 10 ms: every second frame
    assert every == 2 and rows[1] == 2 and (ms[:-2] == 20).all()
    # the last frame (99) 10 ms after the 98th would be too short: in its place
    assert rows[-2:].tolist() == [96, 99] and ms[-2:].tolist() == [30, 20]
    # 30 fps: GIF's 10 ms units, 30 and 40 ms so that the total time is right
    rows, ms, every = frame_plan(90, 1 / 30, every=1)
    assert set(ms.tolist()) == {30, 40} and ms.sum() == 3000
    assert describe(ms, every) == "every input frame, 33.3 ms each on average"
    # a long file: at most MAX_FRAMES frames by default
    rows, ms, every = frame_plan(5000, 0.4)
    assert rows.size <= MAX_FRAMES and every == 3 and rows[-1] == 4999
    # any plan: multiples of 10 ms, none under MIN_FRAME_MS, the running time within 5 ms
    for T_, dt, k, speed in [(97, 0.04, None, 1.0), (97, 0.04, 1, 3.0), (50, 1 / 30, 1, 1.7),
                             (41, 0.4, 7, 0.9), (12, 0.1, 5, 13.0), (3, 0.04, 1, 100.0)]:
        rows, ms, every = frame_plan(T_, dt, k, speed)
        assert rows[-1] == T_ - 1 and (np.diff(rows) > 0).all()
        assert (ms % 10 == 0).all() and (ms >= MIN_FRAME_MS).all()
        step = 1000 * dt / speed  # the last frame: the walk's last dt, MIN_FRAME_MS at least
        true_end = np.append((rows[1:] - rows[0]) * step,
                             (rows[-1] - rows[0]) * step + max(step, MIN_FRAME_MS))
        assert np.abs(np.cumsum(ms) - true_end).max() <= 5 + 1e-9, (T_, dt, k, speed)
    assert describe([120, 120], 3) == "every 3rd input frame, 120 ms each"
    for bad, said in [({"every": 0}, "--every"), ({"speed": 0.0}, "--speed"),
                      ({"speed": float("nan")}, "--speed"), ({"speed": 1e-9}, "--speed"),
                      ({"every": 10**9, "speed": 1e-3}, "--every")]:
        with pytest.raises(ConfigError, match=said):
            frame_plan(10, 0.4, **bad)
    with pytest.raises(ConfigError, match="a frame would play for 800 s, over a GIF's"):
        frame_plan(2001, 0.4, every=2000, speed=1.0)  # over 655.35 s a frame
    assert frame_plan(1700, 0.4, every=1638)[1].max() <= GIF_MAX_MS
    # a step past a short walk: each frame drawn for the time it stands for, none refused
    assert frame_plan(2, 0.4, every=5000)[1].tolist() == [400, 400]
    assert frame_plan(10, 0.4, every=2000)[1].tolist() == [3600, 400]
    with pytest.raises(ConfigError, match=r"5000 frames.*--every 3 or more"):
        frame_plan(5000, 0.4, every=1)


def test_smooth_writes_a_gif_of_every_frame(walk):
    _, _, _, _, gif = walk
    frames, ms = gif_frames(gif)
    assert Image.open(gif).format == "GIF" and Image.open(gif).info["loop"] == 0
    assert len(frames) == T and (ms == 400).all()
    assert (frames[0] != frames[-1]).any()  # it moves
    assert not [p for p in gif.parent.iterdir() if p.name.endswith(".tmp")]


def by_gid(ax, kind):
    """``{track id: artist}`` of the artists of a panel whose gid is ``kind ID``."""
    arts = [*ax.lines, *ax.texts, *ax.patches]
    return {int(a.get_gid().split()[-1]): a for a in arts
            if (a.get_gid() or "").startswith(kind + " ")}


def crosses(ax):
    xs = [ln.get_xydata() for ln in ax.lines if ln.get_marker() == "x"]
    return np.concatenate(xs) if xs else np.zeros((0, 2))


def panels(seq, res, t, relative, trail_s=4.0):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2)
    draw_frame(fig, axes, seq, res, t, frame_context(seq, res, trail_s, relative=relative))
    return fig, axes


def expected_tracks(res, t, trail, where):
    """The track indices drawn at t: a box within ``trail`` frames, a position ``where``."""
    obs = res.extras["observed"]
    seen = [s for s in range(t + 1) if t - s <= trail]
    return [n for n in range(res.N) if obs[seen, n].any() and np.isfinite(where[t, n]).all()]


def assert_two_sigma(line, mean, C):
    """The points of ``line`` lie on the 2-sigma ellipse of ``C`` around ``mean``."""
    d = line.get_xydata() - mean
    np.testing.assert_allclose(np.einsum("ki,ij,kj->k", d, np.linalg.inv(C), d), 4.0,
                               rtol=1e-6)


def check_image_panel(ax, seq, t):
    W, H = (int(v) for v in seq.image_size)
    assert ax.get_xlim() == (0, W) and ax.get_ylim() == (H, 0)  # x right, y down
    assert not ax.xaxis_inverted() and ax.yaxis_inverted()
    boxes = by_gid(ax, "box")
    assert sorted(boxes) == sorted(seq.track_ids[np.isfinite(seq.boxes[t, :, 0])].tolist())
    for n, tid in enumerate(seq.track_ids):
        if tid in boxes:
            u0, v0, u1, v1 = seq.boxes[t, n]
            r = boxes[tid]
            np.testing.assert_allclose([r.get_x(), r.get_y(), r.get_width(), r.get_height()],
                                       [u0, v0, u1 - u0, v1 - v0], atol=1e-9)
    return boxes


def check_tracks(axes, seq, res, t, ctx_trail, where, cov, relative):
    """The dots, ids, ellipses and colours of the panel, per track."""
    obs = res.extras["observed"]
    boxes = check_image_panel(axes[0], seq, t)
    dots, ids = by_gid(axes[1], "track"), by_gid(axes[1], "id")
    ells = by_gid(axes[1], "ellipse")
    want = expected_tracks(res, t, ctx_trail, where)
    assert sorted(dots) == sorted(ids) == sorted(int(seq.track_ids[n]) for n in want)
    filled = []
    for n in want:
        tid = int(seq.track_ids[n])
        np.testing.assert_allclose(dots[tid].get_xydata()[0], where[t, n], atol=1e-12)
        np.testing.assert_allclose(ids[tid].xy, where[t, n], atol=1e-12)
        assert ids[tid].get_text() == str(tid)
        filled.append(dots[tid].get_markerfacecolor() != "none")
        assert filled[-1] == bool(obs[t, n])  # filled: a box now; hollow: predicted
        if obs[t, n]:  # the dot in its box's colour
            assert to_rgba(dots[tid].get_color()) == to_rgba(boxes[tid].get_edgecolor())
        assert_two_sigma(ells[tid], where[t, n], cov[t, n])
    assert any(filled) and not all(filled)  # both kinds checked
    assert len({to_rgba(d.get_color()) for d in dots.values()}) > 1


@pytest.mark.parametrize("t", [3, T - 1])
def test_world_panel_draws_the_estimate_and_the_truth(walk, t):
    import matplotlib.pyplot as plt

    seq, _, res, _, _ = walk
    fig, axes = panels(seq, res, t, relative=False)
    check_tracks(axes, seq, res, t, 10, res.positions, res.positions_cov, relative=False)
    trails = by_gid(axes[1], "trail")
    for n in expected_tracks(res, t, 10, res.positions):
        np.testing.assert_allclose(trails[int(seq.track_ids[n])].get_xydata(),
                                   res.positions[: t + 1, n], atol=1e-12)
    # the truth: each true position moved into the first camera's frame by gtsam, track by
    # track, drawn over the dots
    p0 = gtsam.Pose2(*seq.gt_camera[0])
    truth = np.array([p0.transformTo(seq.gt_positions[t, n])
                      for n in expected_tracks(res, t, 10, res.positions)
                      if np.isfinite(seq.gt_positions[t, n]).all()])
    np.testing.assert_allclose(crosses(axes[1]), truth, atol=1e-9)
    x_line = [ln for ln in axes[1].lines if ln.get_marker() == "x"][0]
    assert x_line.get_zorder() > max(d.get_zorder() for d in by_gid(axes[1], "track").values())
    plt.close(fig)


def test_camera_panel_draws_relative_positions(walk):
    import matplotlib.pyplot as plt

    seq, _, res, _, _ = walk
    t = T - 1
    rel, rel_cov = res.extras["rel_positions"], res.extras["rel_positions_cov"]
    # the relative covariances are not the world ones (else the check below could not tell)
    assert not np.allclose(rel_cov[t][np.isfinite(rel_cov[t]).all((1, 2))],
                           res.positions_cov[t][np.isfinite(rel_cov[t]).all((1, 2))])
    fig, axes = panels(seq, res, t, relative=True)
    check_tracks(axes, seq, res, t, 10, rel, rel_cov, relative=True)
    # each path: the world estimate seen from this frame's estimated camera (transformTo)
    cam = gtsam.Pose2(*res.camera[t])
    trails = by_gid(axes[1], "trail")
    for n in expected_tracks(res, t, 10, rel):
        want = [cam.transformTo(res.positions[s, n]) for s in range(t + 1)]
        np.testing.assert_allclose(trails[int(seq.track_ids[n])].get_xydata(), want,
                                   atol=1e-9)
    # the truth seen from the true camera of that frame (gtsam's transformTo)
    pose = gtsam.Pose2(*seq.gt_camera[t])
    truth = np.array([pose.transformTo(seq.gt_positions[t, n])
                      for n in expected_tracks(res, t, 10, rel)
                      if np.isfinite(seq.gt_positions[t, n]).all()])
    np.testing.assert_allclose(crosses(axes[1]), truth, atol=1e-9)
    plt.close(fig)


def test_trail_drops_old_tracks_and_cuts_paths(walk):
    import matplotlib.pyplot as plt

    seq, _, res, _, _ = walk
    t, trail = T - 1, 2  # 0.8 s at dt 0.4
    assert trail < T - 1
    short = expected_tracks(res, t, trail, res.positions)
    assert len(short) < len(expected_tracks(res, t, T, res.positions))  # some drop out
    fig, axes = panels(seq, res, t, relative=False, trail_s=0.8)
    assert sorted(by_gid(axes[1], "track")) == sorted(int(seq.track_ids[n]) for n in short)
    trails = by_gid(axes[1], "trail")
    for n in short:
        np.testing.assert_allclose(trails[int(seq.track_ids[n])].get_xydata(),
                                   res.positions[t - trail: t + 1, n], atol=1e-12)
    plt.close(fig)


def heading_vertex(line):
    """The directions (rad) of the vertices of a line's marker, as drawn."""
    m = MarkerStyle(line.get_marker())
    v = m.get_path().transformed(m.get_transform()).vertices
    v = v[np.linalg.norm(v, axis=1) > 1e-9]
    return np.arctan2(v[:, 1], v[:, 0])


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@pytest.mark.parametrize("relative", [False, True])
def test_camera_marker_and_field_of_view_follow_the_yaw(walk, relative):
    """A camera turned 1 rad to the left and a principal point off centre: the triangle has
    a vertex along the heading, the wedge spans atan2(cx, fx) to the left (+y) and
    atan2(W - cx, fx) to the right."""
    import matplotlib.pyplot as plt

    seq, _, res, _, _ = walk
    t = 4
    K = seq.intrinsics.copy()
    K[0, 2] = 400.0
    seq2 = replace(seq, intrinsics=K)
    cam = res.camera.copy()
    cam[t, 2] = 1.0
    res2 = replace(res, camera=cam)
    fig, axes = panels(seq2, res2, t, relative=relative)
    x, y, yaw = (0.0, 0.0, 0.0) if relative else cam[t]
    marker = [ln for ln in axes[1].lines if ln.get_gid() == "camera"][0]
    np.testing.assert_allclose(marker.get_xydata()[0], [x, y], atol=1e-12)
    assert np.abs(wrap(heading_vertex(marker) - yaw)).min() < 1e-6
    wedge = [p for p in axes[1].patches if p.get_gid() == "field of view"][0].get_xy()
    np.testing.assert_allclose(wedge[0], [x, y], atol=1e-12)
    ang = wrap(np.arctan2(wedge[1:, 1] - y, wedge[1:, 0] - x) - yaw)
    fx, W = K[0, 0], seq.image_size[0]
    assert ang.max() == pytest.approx(math.atan2(400.0, fx), abs=1e-6)  # left: +y
    assert ang.min() == pytest.approx(-math.atan2(W - 400.0, fx), abs=1e-6)
    plt.close(fig)


def hand_made(seq, res, tracks: bool, finite: bool):
    """A result of ``seq`` without its input_digest: ``tracks`` False: no track at all;
    ``finite`` False: every estimate NaN."""
    extras = {k: v for k, v in res.extras.items() if k != "input_digest"}
    if not tracks:
        cut = slice(0, 0)
        seq = replace(seq, track_ids=seq.track_ids[cut], boxes=seq.boxes[:, cut],
                      gt_positions=seq.gt_positions[:, cut])
        per_track = ("observed", "rel_positions", "rel_positions_cov")
        extras = {**extras, **{k: extras[k][:, cut] for k in per_track}}
        res = replace(res, track_ids=res.track_ids[cut], positions=res.positions[:, cut],
                      positions_cov=res.positions_cov[:, cut],
                      raw_positions=res.raw_positions[:, cut])
    if not finite:
        nan = {f: np.full_like(getattr(res, f), np.nan)
               for f in ("camera", "positions", "camera_cov", "positions_cov", "raw_camera",
                         "raw_positions")}
        extras = {**extras, "rel_positions": np.full_like(extras["rel_positions"], np.nan),
                  "rel_positions_cov": np.full_like(extras["rel_positions_cov"], np.nan)}
        res = replace(res, **nan)
    return seq, replace(res, extras=extras)


def legend_texts(ax):
    return [tx.get_text() for tx in ax.get_legend().get_texts()]


@pytest.mark.parametrize("relative", [False, True])
def test_layout_is_fixed_and_quiet_on_any_frame(walk, relative):
    """The same axes and legend on every frame, the legend inside the figure, no warning:
    frames with and without boxes, no tracks at all, an estimate all NaN."""
    import matplotlib.pyplot as plt

    seq, _, res, _, _ = walk
    empty_seq = replace(seq, boxes=seq.boxes.copy())
    empty_seq.boxes[0] = np.nan
    obs = res.extras["observed"].copy()
    obs[0] = False
    cases = [(empty_seq, replace(res, extras={**res.extras, "observed": obs})),
             hand_made(seq, res, tracks=False, finite=True),
             hand_made(seq, res, tracks=False, finite=False),
             hand_made(seq, res, tracks=True, finite=False)]
    for s, r in cases:
        fig, axes = new_figure(s, 40)
        ctx = frame_context(s, r, relative=relative)
        lo, hi = ctx["lims"]
        assert np.isfinite([lo, hi]).all() and (hi - lo >= MIN_SPAN_M).all()
        seen = []
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            for t in (0, T - 1):
                draw_frame(fig, axes, s, r, t, ctx)
                fig.canvas.draw()
                box = axes[1].get_legend().get_window_extent()
                seen.append((tuple(axes[0].get_position().bounds),
                             tuple(axes[1].get_position().bounds), tuple(box.bounds),
                             legend_texts(axes[1])))
                assert box.x1 <= fig.bbox.x1 and box.y0 >= 0 and box.y1 <= fig.bbox.y1
        assert seen[0] == seen[1]
        if not ctx["drawn"].any():  # no track (none, or all NaN): no word of them
            assert not any("tracks" in x or "pedestrians" in x for x in seen[0][3]), seen[0]
            assert axes[1].get_title().endswith(", no pedestrian track"), axes[1].get_title()
        else:
            assert "2 sigma, tracks" in " ".join(seen[0][3]), seen[0]
        plt.close(fig)
    # the legend: the network alone only beside a refined camera; the 2-sigma entries in the
    # colours drawn: the camera's blue, the tracks' (each its own colour) grey
    fig, axes = panels(seq, res, 3, relative=False)
    texts = legend_texts(axes[1])
    assert "camera, network alone" in texts and "camera, refined" in texts
    sigma = {h.get_label(): to_rgba(h.get_color())[:3]
             for h in axes[1].get_legend().legend_handles if "2 sigma" in h.get_label()}
    assert list(sigma) == ["2 sigma, camera", "2 sigma, tracks"]
    drawn = [ln for ln in axes[1].get_lines() if ln.get_gid() == "camera ellipse"]
    assert drawn and sigma["2 sigma, camera"] == to_rgba(drawn[0].get_color())[:3]
    assert sigma["2 sigma, tracks"] == to_rgba("0.5")[:3]
    off = replace(res, extras={**res.extras, "refine": np.array("off")})
    fig2, axes2 = panels(seq, off, 3, relative=False)
    texts = legend_texts(axes2[1])
    assert "camera, estimate" in texts and "camera, network alone" not in texts
    plt.close(fig)
    plt.close(fig2)


def test_cli_writes_both_frames(walk, tmp_path, capsys, monkeypatch):
    _, src, _, out, _ = walk
    monkeypatch.setattr(animate, "SECONDS_PER_FRAME", 10.0)  # a "long" plan: said first
    got = {}
    for frame, trail in (("world", "4"), ("camera", "4"), ("world", "0.4")):
        gif = tmp_path / f"{frame}{trail}.gif"
        assert main([str(out), "--sequence", str(src), "--out", str(gif), "--frame", frame,
                     "--every", "3", "--trail", trail]) == 0
        std = capsys.readouterr()
        assert (f"wrote 4 frames (every 3rd input frame, 900.0 ms each on average) to {gif}"
                in std.out)
        assert "drawing 4 of 9 frames (every 3rd input frame" in std.err
        got[frame, trail], ms = gif_frames(gif)
        np.testing.assert_array_equal(ms, [1200, 1200, 800, 400])  # rows 0, 3, 6, 8
    assert (got["world", "4"] != got["camera", "4"]).any()
    assert (got["world", "4"] != got["world", "0.4"]).any()


def test_bad_arguments_are_one_line_errors(walk, tmp_path, capsys):
    seq, src, res, out, _ = walk
    other = save_sequence(load_sequence(EXAMPLES / "hotel_ideal.npz").first_frames(T),
                          tmp_path / "hotel.npz")
    keep = tmp_path / "keep.gif"
    keep.write_bytes(b"old")
    (tmp_path / "a.gif").mkdir()
    new = tmp_path / "new" / "sub" / "w.gif"
    mot = EXAMPLES / "students_25fps.mot.txt"
    base = [str(out), "--sequence", str(src), "--out"]
    cases = [
        (base + [str(tmp_path / "w.mp4")], "ending in .gif"),
        ([str(out), "--sequence", str(other), "--out", str(keep)], "do not match"),
        (base + [str(keep), "--every", "0"], "--every"),
        (base + [str(keep), "--speed", "-1"], "--speed"),
        (base + [str(keep), "--speed", "1e-9"], "--speed"),
        (base + [str(keep), "--every", "1000000000", "--speed", "0.001"], "--every"),
        (base + [str(keep), "--trail", "nan"], "--trail"),
        (base + [str(keep), "--dpi", "10"], "--dpi"),
        (base + [str(src)], "--sequence"),
        (base + [str(tmp_path / "a.gif")], "is a folder"),
        ([str(out), "--sequence", str(mot), "--out", str(keep)], "import-mot"),
        (base + [str(new), "--every", "0"], "--every"),
        ([str(out), "--sequence", str(other), "--out", str(new)], "do not match"),
    ]
    for argv, said in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and "\n" not in err and said in err, (argv, err)
    assert keep.read_bytes() == b"old"  # refused before any drawing: the old file stands
    assert not (tmp_path / "new").exists()  # a refused run makes no folder
    # a result of other boxes (same shape): its input_digest says so
    moved = seq.first_frames(T)
    moved.boxes = moved.boxes + 3.0
    with pytest.raises(ConfigError, match="was not made from"):
        animate_result(moved, res, tmp_path / "x.gif")
    with pytest.raises(ConfigError, match="is a folder"):
        animate_result(seq, res, tmp_path / "a.gif")
    # the camera-frame view of a refine-off result: no rel_positions
    off = tmp_path / "off.result.npz"
    assert smooth([str(src), "--out", str(off), "--refine", "off", "--quiet"]) == 0
    assert main([str(off), "--sequence", str(src), "--out", str(keep), "--frame",
                 "camera"]) == 2
    assert "rel_positions" in capsys.readouterr().err


def test_smooth_refuses_a_bad_animate_name_before_the_work(walk, tmp_path, capsys):
    _, src, _, _, _ = walk
    res = tmp_path / "r.result.npz"
    (tmp_path / "a.gif").mkdir()
    for bad, said in ((tmp_path / "a.png", "ending in .gif"), (tmp_path / "a.gif", "folder")):
        assert smooth([str(src), "--out", str(res), "--animate", str(bad)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: --animate") and "\n" not in err and said in err
        assert not res.exists()


def test_help_states_the_limits(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "resolution, 20 to 300" in out and "camera needs a refine-on result" in out
    assert "dropped dashed grey" in out and f"at most {MAX_FRAMES} frames" in out
