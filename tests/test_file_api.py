"""The Python file API answers a user's slips in one line: ``Estimator.run`` given a path, a
``refine`` string, an ``estimate`` its protocol cannot give, the one-step protocol without
ground truth; ``plot_result`` over another file's sequence or to a name not ending in .png;
``load_result`` with a documented extra of the wrong shape."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from hybrid_vb.errors import ConfigError, FormatError
from hybrid_vb.sequence import load_result, load_sequence, save_result
from hybrid_vb.smooth import Estimator

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def est():
    return Estimator()


@pytest.fixture(scope="module")
def hotel():
    return load_sequence(EXAMPLES / "hotel_ideal.npz").first_frames(6)


@pytest.mark.parametrize("args, said", [
    ((str(EXAMPLES / "hotel_ideal.npz"), "rollout", True), "seq must be a Sequence"),
    (("SEQ", "rollout", "off"), "refine must be True or False, got 'off'"),
    (("SEQ", "rollout", False, None, "batch"), "estimate 'batch' needs protocol 'rollout' "
     "and refine True, got 'rollout' and False"),
    (("SEQ", "one-step", True, None, "smoothed"), "estimate 'smoothed' needs protocol"),
    (("BARE", "one-step", True), "sequence: the one-step protocol reads the true state"),
])
def test_run_refuses_a_slip_in_one_line(est, hotel, args, said):
    seq = {"SEQ": hotel, "BARE": hotel.without_ground_truth()}
    args = tuple(seq.get(a, a) if isinstance(a, str) else a for a in args)
    with pytest.raises(ConfigError) as err:
        est.run(*args)
    assert said in str(err.value) and "\n" not in str(err.value)


def test_plot_result_refuses_another_files_result(est, hotel, tmp_path):
    res, _, _ = est.run(hotel, "rollout", True)
    other = load_sequence(EXAMPLES / "students_noisy.npz")
    from hybrid_vb.plots import plot_result

    with pytest.raises(ConfigError, match="result: was not made from students"):
        plot_result(other, res, tmp_path / "p.png", name="students")
    assert not (tmp_path / "p.png").exists()
    assert plot_result(hotel, res, tmp_path / "p.png").is_file()
    # a PNG is all it writes: another suffix or none is refused, nothing written
    for bad in ("api.jpg", "api.pdf", "api"):
        with pytest.raises(ConfigError) as err:
            plot_result(hotel, res, tmp_path / bad)
        assert str(err.value) == (f"{tmp_path / bad}: a plot is written as a PNG; give a name "
                                  "ending in .png")
        assert not (tmp_path / bad).exists()
    assert Image.open(plot_result(hotel, res, tmp_path / "p.PNG")).format == "PNG"


@pytest.mark.parametrize("key, shape", [("rel_positions", (5, 3, 2)), ("keyframe", (3,)),
                                        ("observed", (2, 2)),
                                        ("rel_positions_cov", (6, 1, 2, 2))])
def test_load_result_checks_the_extras_export_and_plots_read(est, hotel, tmp_path, key, shape):
    res, _, _ = est.run(hotel, "rollout", True)
    good = save_result(res, tmp_path / "good.result.npz")
    assert load_result(good).extras[key].shape != shape
    arrays = dict(np.load(good, allow_pickle=False))
    arrays[key] = np.zeros(shape, dtype=arrays[key].dtype)
    np.savez(tmp_path / "bad.result.npz", **arrays)
    with pytest.raises(FormatError, match=rf"key '{key}': expected shape .*got "):
        load_result(tmp_path / "bad.result.npz")


def test_the_export_helpers_refuse_rows_of_another_length(est, hotel):
    from hybrid_vb.export import camera_tum, tracks_csv

    res, _, _ = est.run(hotel, "rollout", True)
    with pytest.raises(ConfigError, match=r"result: frame_ids: expected shape \(6,\)"):
        tracks_csv(res, frame_ids=np.arange(3))
    for bad in (None, np.arange(4) * 0.4):
        with pytest.raises(ConfigError, match=r"timestamps: expected shape \(6,\)"):
            camera_tum(res, bad)
    text, n = camera_tum(res, np.arange(6) * 0.4)
    assert n == 6 and text.count("\n") == 7
    assert tracks_csv(res, frame_ids=np.arange(6) + 100)[1] > 0
