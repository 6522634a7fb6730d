"""python -m hybrid_vb.animate and smooth --animate: a GIF of every frame, its panels drawn in
the right frames (checked against gtsam.Pose2), frame durations that keep real time in GIF's
10 ms units, and bad arguments refused in one line."""

from pathlib import Path

import gtsam
import matplotlib
import numpy as np
import pytest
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
    # every 4th and the last frame; each shown until the next one drawn, the last for a step
    rows, ms, every = frame_plan(10, 0.4, every=4)
    np.testing.assert_array_equal(rows, [0, 4, 8, 9])
    np.testing.assert_array_equal(ms, [1600, 1600, 400, 1600])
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
        true_end = np.append(rows[1:] - rows[0], rows[-1] - rows[0] + every) * 1000 * dt / speed
        assert np.abs(np.cumsum(ms) - true_end).max() <= 5 + 1e-9, (T_, dt, k, speed)
    assert describe([120, 120], 3) == "every 3rd input frame, 120 ms each"
    for bad, said in [({"every": 0}, "--every"), ({"speed": 0.0}, "--speed"),
                      ({"speed": float("nan")}, "--speed"), ({"speed": 1e-9}, "--speed"),
                      ({"every": 10**9}, "--every")]:
        with pytest.raises(ConfigError, match=said):
            frame_plan(10, 0.4, **bad)
    with pytest.raises(ConfigError, match="GIF"):  # over 655.35 s a frame
        frame_plan(10, 0.4, every=2000, speed=1.0)
    assert frame_plan(10, 0.4, every=1638)[1].max() <= GIF_MAX_MS
    with pytest.raises(ConfigError, match=r"5000 frames.*--every 3 or more"):
        frame_plan(5000, 0.4, every=1)


def test_smooth_writes_a_gif_of_every_frame(walk):
    _, _, _, _, gif = walk
    frames, ms = gif_frames(gif)
    assert Image.open(gif).format == "GIF" and Image.open(gif).info["loop"] == 0
    assert len(frames) == T and (ms == 400).all()
    assert (frames[0] != frames[-1]).any()  # it moves
    assert not [p for p in gif.parent.iterdir() if p.name.endswith(".tmp")]


def markers(ax):
    """The ``o`` markers of a panel: ``(xy (k, 2), filled (k,))``."""
    lines = [ln for ln in ax.lines if ln.get_marker() == "o"]
    xy = np.array([ln.get_xydata()[0] for ln in lines]).reshape(-1, 2)
    filled = np.array([ln.get_markerfacecolor() != "none" for ln in lines])
    return xy, filled


def crosses(ax):
    xs = [ln.get_xydata() for ln in ax.lines if ln.get_marker() == "x"]
    return np.concatenate(xs) if xs else np.zeros((0, 2))


def panels(seq, res, t, relative):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2)
    draw_frame(fig, axes, seq, res, t, frame_context(seq, res, relative=relative))
    return fig, axes


@pytest.mark.parametrize("t", [3, T - 1])
def test_world_panel_draws_the_estimate_and_the_truth(walk, t):
    import matplotlib.pyplot as plt

    seq, _, res, _, _ = walk
    fig, axes = panels(seq, res, t, relative=False)
    xy, filled = markers(axes[1])
    obs = res.extras["observed"]
    seen = np.flatnonzero(obs[: t + 1].any(0) & np.isfinite(res.positions[t]).all(1))
    assert len(xy) == len(seen) > 0
    np.testing.assert_allclose(np.sort(xy, 0), np.sort(res.positions[t, seen], 0), atol=1e-12)
    # a filled dot where the track has a box now, hollow where it is predicted
    assert filled.sum() == int(obs[t, seen].sum())
    # the truth: each true position moved into the first camera's frame by gtsam
    p0 = gtsam.Pose2(*seq.gt_camera[0])
    truth = np.array([p0.transformTo(seq.gt_positions[t, n]) for n in seen
                      if np.isfinite(seq.gt_positions[t, n]).all()])
    np.testing.assert_allclose(np.sort(crosses(axes[1]), 0), np.sort(truth, 0), atol=1e-9)
    # the camera's boxes: one rectangle per box of the frame, at the input's pixels
    rects = [(p.get_x(), p.get_y(), p.get_width(), p.get_height()) for p in axes[0].patches]
    boxes = seq.boxes[t][np.isfinite(seq.boxes[t, :, 0])]
    want = np.c_[boxes[:, :2], boxes[:, 2:] - boxes[:, :2]]
    np.testing.assert_allclose(np.sort(np.array(rects), 0), np.sort(want, 0), atol=1e-9)
    plt.close(fig)


def test_camera_panel_draws_relative_positions(walk):
    import matplotlib.pyplot as plt

    seq, _, res, _, _ = walk
    t = T - 1
    fig, axes = panels(seq, res, t, relative=True)
    xy, _ = markers(axes[1])
    rel = res.extras["rel_positions"][t]
    seen = np.flatnonzero(res.extras["observed"][: t + 1].any(0) & np.isfinite(rel).all(1))
    np.testing.assert_allclose(np.sort(xy, 0), np.sort(rel[seen], 0), atol=1e-12)
    # the truth seen from the true camera of that frame (gtsam's transformTo)
    pose = gtsam.Pose2(*seq.gt_camera[t])
    truth = np.array([pose.transformTo(seq.gt_positions[t, n]) for n in seen
                      if np.isfinite(seq.gt_positions[t, n]).all()])
    np.testing.assert_allclose(np.sort(crosses(axes[1]), 0), np.sort(truth, 0), atol=1e-9)
    plt.close(fig)


def test_cli_writes_both_frames(walk, tmp_path, capsys, monkeypatch):
    _, src, _, out, _ = walk
    monkeypatch.setattr(animate, "SECONDS_PER_FRAME", 10.0)  # a "long" plan: said first
    got = {}
    for frame, trail in (("world", "4"), ("camera", "4"), ("world", "0.4")):
        gif = tmp_path / f"{frame}{trail}.gif"
        assert main([str(out), "--sequence", str(src), "--out", str(gif), "--frame", frame,
                     "--every", "3", "--trail", trail]) == 0
        std = capsys.readouterr()
        assert (f"wrote 4 frames (every 3rd input frame, 1100.0 ms each on average) to {gif}"
                in std.out)
        assert "drawing 4 of 9 frames (every 3rd input frame" in std.err
        got[frame, trail], ms = gif_frames(gif)
        np.testing.assert_array_equal(ms, [1200, 1200, 800, 1200])  # rows 0, 3, 6, 8
    assert (got["world", "4"] != got["camera", "4"]).any()
    assert (got["world", "4"] != got["world", "0.4"]).any()


def test_bad_arguments_are_one_line_errors(walk, tmp_path, capsys):
    seq, src, res, out, _ = walk
    other = save_sequence(load_sequence(EXAMPLES / "hotel_ideal.npz").first_frames(T),
                          tmp_path / "hotel.npz")
    keep = tmp_path / "keep.gif"
    keep.write_bytes(b"old")
    cases = [
        ([str(out), "--sequence", str(src), "--out", str(tmp_path / "w.mp4")], "ending in .gif"),
        ([str(out), "--sequence", str(other), "--out", str(keep)], "do not match"),
        ([str(out), "--sequence", str(src), "--out", str(keep), "--every", "0"], "--every"),
        ([str(out), "--sequence", str(src), "--out", str(keep), "--speed", "-1"], "--speed"),
        ([str(out), "--sequence", str(src), "--out", str(keep), "--speed", "1e-9"], "--speed"),
        ([str(out), "--sequence", str(src), "--out", str(keep), "--every", "1000000000"],
         "--every"),
        ([str(out), "--sequence", str(src), "--out", str(keep), "--trail", "nan"], "--trail"),
        ([str(out), "--sequence", str(src), "--out", str(src)], "--sequence"),
    ]
    for argv, said in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and "\n" not in err and said in err, (argv, err)
    assert keep.read_bytes() == b"old"  # refused before any drawing: the old file stands
    # a result of other boxes (same shape): its input_digest says so
    moved = seq.first_frames(T)
    moved.boxes = moved.boxes + 3.0
    with pytest.raises(ConfigError, match="was not made from"):
        animate_result(moved, res, tmp_path / "x.gif")
    # the camera-frame view of a refine-off result: no rel_positions
    off = tmp_path / "off.result.npz"
    assert smooth([str(src), "--out", str(off), "--refine", "off", "--quiet"]) == 0
    assert main([str(off), "--sequence", str(src), "--out", str(keep), "--frame",
                 "camera"]) == 2
    assert "rel_positions" in capsys.readouterr().err


def test_smooth_refuses_a_bad_animate_name_before_the_work(walk, tmp_path, capsys):
    _, src, _, _, _ = walk
    res = tmp_path / "r.result.npz"
    assert smooth([str(src), "--out", str(res), "--animate", str(tmp_path / "a.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --animate") and "\n" not in err
    assert not res.exists()
