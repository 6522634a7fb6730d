"""hybrid_vb.plots.draw_result (smooth's --plot): what its legend and titles say for each kind
of result, and a layout that keeps the legend inside the figure."""

from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest

from hybrid_vb.plots import draw_result
from hybrid_vb.sequence import load_sequence
from hybrid_vb.smooth import Estimator

matplotlib.use("Agg")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def est():
    return Estimator()


@pytest.fixture(scope="module")
def hotel():
    return load_sequence(EXAMPLES / "hotel_ideal.npz").first_frames(6)


def labels(fig, panel):
    """The labels of a panel's lines (those not starting with '_')."""
    return [ln.get_label() for ln in fig.axes[panel].get_lines()
            if not ln.get_label().startswith("_")]


def test_refine_off_draws_no_network_alone_under_the_estimate(est, hotel):
    res = est.run(hotel, "rollout", False)[0]
    np.testing.assert_array_equal(res.raw_camera, res.camera)  # the same trajectory
    fig = draw_result(hotel, res)
    for panel in (0, 1):
        assert "camera, estimate" in labels(fig, panel)
        assert not any("network alone" in la for la in labels(fig, panel)), labels(fig, panel)
    plt.close(fig)
    on = est.run(hotel, "rollout", True)[0]
    fig = draw_result(hotel, on)
    assert {"camera, network alone", "camera, refined"} <= set(labels(fig, 1))
    plt.close(fig)


@pytest.mark.parametrize("kind", ["gyro", "wheel"])
def test_refined_label_says_odometry_whenever_the_run_read_it(est, hotel, kind):
    """A gyroscope's turns alone: the graph has them, the label says so, but there is no dead
    reckoning to draw; wheel odometry: both. Readings all implausible (dropped by the run):
    the label says none."""
    from dataclasses import replace

    from hybrid_vb.data.odometry import OdometryConfig, with_odometry

    seq = with_odometry(hotel, OdometryConfig(kind=kind), seed=1)
    assert np.isnan(seq.odometry[:, :2]).all() == (kind == "gyro")
    res = est.run(seq, "rollout", True, None, "batch")[0]
    fig = draw_result(seq, res)
    got = labels(fig, 1)
    assert "camera, refined with odometry" in got, got
    assert ("camera, odometry alone (dead reckoning)" in got) == (kind == "wheel"), got
    plt.close(fig)
    if kind == "wheel":  # 100 m a step: every reading dropped, none in the graph
        wild = replace(seq, odometry=np.tile([100.0, 0.0, 0.0], (seq.T - 1, 1)))
        with pytest.warns(Warning, match="odometry"):
            res = est.run(wild, "rollout", True, None, "batch")[0]
        fig = draw_result(wild, res)
        assert "camera, refined" in labels(fig, 1), labels(fig, 1)
        plt.close(fig)


@pytest.mark.parametrize("protocol, refine, estimate, said", [
    ("rollout", True, "batch", "batch estimate"), ("rollout", True, "online", "online estimate"),
    ("rollout", True, "smoothed", "fixed-lag smoothed estimate"),
    ("rollout", False, "online", "network alone"),
    ("one-step", True, "online", "online estimate, one-step")])
def test_title_names_the_estimate_drawn(est, hotel, protocol, refine, estimate, said):
    res = est.run(hotel, protocol, refine, None, estimate)[0]
    fig = draw_result(hotel, res)
    assert fig.axes[0].get_title() == (f"hotel, {said}: tracks (lines) over the truth (grey "
                                       "dots), 2-sigma at their ends")
    plt.close(fig)


def test_no_pedestrians_no_words_about_tracks_or_their_truth(est, hotel):
    from dataclasses import replace

    seq = replace(hotel, boxes=hotel.boxes[:, :0], gt_positions=hotel.gt_positions[:, :0],
                  track_ids=hotel.track_ids[:0])
    res = est.run(seq, "rollout", True, None, "batch")[0]
    fig = draw_result(seq, res)
    assert fig.axes[0].get_title() == "hotel, batch estimate: no pedestrian track"
    plt.close(fig)
    bare = replace(seq.without_ground_truth(), scene="")  # nor without the truth
    fig = draw_result(bare, res, name="walk")
    assert fig.axes[0].get_title() == "walk, batch estimate: no pedestrian track"
    plt.close(fig)


@pytest.mark.parametrize("frames", [2, 30])
def test_legend_inside_the_figure_under_a_near_square_camera_panel(est, frames):
    """Two frames: the camera barely moves, its panel is near square and fills the height;
    the whole walk (30 frames): a flat panel, the legend right under it."""
    seq = load_sequence(EXAMPLES / "students_noisy.npz").first_frames(frames)
    fig = draw_result(seq, est.run(seq, "rollout", True, None, "batch")[0])
    fig.canvas.draw()
    ax = fig.axes[1]
    box = ax.get_legend().get_window_extent()
    assert (fig.bbox.x0 <= box.x0 and box.x1 <= fig.bbox.x1 and fig.bbox.y0 < box.y0
            and box.y1 <= fig.bbox.y1), (box, fig.bbox)
    # below the axes and their x label still
    assert box.y1 < ax.xaxis.label.get_window_extent().y0
    w, h = ax.get_window_extent().size
    assert (h > 0.8 * w) == (frames == 2), (w, h)  # the case each stands for
    plt.close(fig)
