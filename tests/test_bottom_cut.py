"""``bottom_cut`` (the boxes the frame's bottom border cut, as ``import-mot`` judged them
before moving the boxes) reaches every estimate path, not only the stream: the keyframe
sequence, the first-frames copy, the rollout over the keyframes as a whole (models that read
smoothed box tracks) and the one-step protocol; and a malformed one is refused in one line."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb.errors import FormatError
from hybrid_vb.framerate import keyframe_sequence, plan_keyframes
from hybrid_vb.sequence import load_sequence
from hybrid_vb.smoother import clipped_bottom

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _with_cut(seq, mask):
    return dataclasses.replace(seq, extras={**seq.extras, "bottom_cut": mask})


def _clipped_mask(seq) -> np.ndarray:
    """The image-height rule, frame by frame: what ``bottom_cut`` says for a level file."""
    h = seq.image_size[1]
    out = np.zeros(seq.boxes.shape[:2], dtype=bool)
    for t, n in zip(*np.nonzero(seq.observed)):
        out[t, n] = clipped_bottom(seq.boxes[t, n], h)
    return out


@pytest.fixture(scope="module")
def est():
    from hybrid_vb.smooth import Estimator

    return Estimator()


def test_the_keyframe_and_first_frames_copies_cut_bottom_cut_with_the_boxes():
    seq = load_sequence(EXAMPLES / "hotel_ideal.npz")
    mask = np.zeros(seq.boxes.shape[:2], dtype=bool)
    mask[np.arange(seq.T), np.arange(seq.T) % seq.N] = True
    seq = _with_cut(seq, mask)
    head = seq.first_frames(7)
    np.testing.assert_array_equal(head.extras["bottom_cut"], mask[:7])
    # read as a 5 Hz file: every second frame is a keyframe
    kf = plan_keyframes(seq.dt / 2, seq.T, step=seq.dt)
    assert not kf.identity
    sub = keyframe_sequence(seq, kf)
    np.testing.assert_array_equal(sub.extras["bottom_cut"], mask[kf.index])
    assert sub.boxes.shape[:2] == sub.extras["bottom_cut"].shape


@pytest.mark.parametrize("value, says", [
    (np.zeros((3, 4), dtype=bool), "expected shape"),
    (None, "expected a bool dtype"),
])
def test_a_malformed_bottom_cut_is_refused_in_one_line(tmp_path, value, says):
    seq = load_sequence(EXAMPLES / "hotel_ideal.npz")
    if value is None:
        value = np.zeros(seq.boxes.shape[:2], dtype=np.float64)
    path = tmp_path / "s.npz"
    np.savez(path, **{**seq.to_arrays(), "bottom_cut": value})
    with pytest.raises(FormatError, match=f"key 'bottom_cut': {says}") as e:
        load_sequence(path)
    assert "\n" not in str(e.value)


def test_the_rollout_over_the_keyframes_reads_bottom_cut(est):
    """The eth example has one box on the bottom border (frame 17). ``bottom_cut`` saying the
    same as the image-height rule changes nothing; saying it is whole (as a levelled file's
    moved box would be read without the flag) changes the estimate."""
    from hybrid_vb.hybrid import run_rollout

    seq = load_sequence(EXAMPLES / "eth_noisy.npz").without_ground_truth().first_frames(20)
    clipped = _clipped_mask(seq)
    assert clipped.sum() == 1

    def cam(s):
        return run_rollout(est.model, s, est.smoother_cfg).camera

    plain = cam(seq)
    np.testing.assert_array_equal(cam(_with_cut(seq, clipped)), plain)
    assert np.abs(cam(_with_cut(seq, np.zeros_like(clipped))) - plain).max() > 1e-6


def test_the_one_step_protocol_reads_bottom_cut(est):
    """Under the one-step protocol (hotel: one box on the border, frame 19): ``bottom_cut``
    saying the same as the image-height rule changes nothing; flagging every box of track 0
    as cut leaves it no height sample (it falls back on the assumed height), which moves its
    estimate."""
    from hybrid_vb.hybrid import run_one_step

    seq = load_sequence(EXAMPLES / "hotel_ideal.npz").first_frames(21)
    clipped = _clipped_mask(seq)
    assert clipped.sum() == 1

    def pos(s):
        return run_one_step(est.model, s, est.one_step_cfg).positions

    plain = pos(seq)
    np.testing.assert_array_equal(pos(_with_cut(seq, clipped)), plain)
    all0 = np.zeros_like(clipped)
    all0[:, 0] = seq.observed[:, 0]
    changed = np.abs(np.nan_to_num(pos(_with_cut(seq, all0)) - plain)).max(axis=(0, 2))
    assert changed[0] > 1e-3
