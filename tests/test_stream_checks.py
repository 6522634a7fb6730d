"""The streaming API's checks beyond a malformed argument (hybrid_vb.stream_checks): the
constructor refuses non-numbers, an estimator cannot be pickled or copied, the gap warning
says the stamps are seconds."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from hybrid_vb import OnlineEstimator, StreamCopyError, StreamGapWarning, StreamInputError
from hybrid_vb.data.mot import camera_intrinsics
from hybrid_vb.smooth import Estimator

K = camera_intrinsics(369.5, 369.5, 640, 360)
GOOD = {1: [600.0, 400.0, 640.0, 500.0]}  # feet below the horizon row 360: usable


@pytest.fixture(scope="module")
def est():
    return Estimator()


@pytest.mark.parametrize("kw, words", [
    (dict(image_size=(1280.5, 720)), r"^image_size must be whole numbers of pixels, got "
                                     r"\[1280\.5, 720\.0\]$"),
    (dict(image_size=("1280", "720")), r"^image_size must be \(width, height\)"),
    (dict(camera_height="1.6"), r"^camera_height must be a number of metres, got '1\.6'$"),
    (dict(camera_height=[1.6]), r"^camera_height must be one number of metres"),
    (dict(pedestrian_height="1.7"), r"^pedestrian_height must be a number of metres"),
    (dict(pedestrian_height=True), r"^pedestrian_height must be a number of metres"),
    (dict(intrinsics=K.astype(str)), r"^intrinsics must be a \(3, 3\) pinhole matrix of "
                                     r"numbers"),
])
def test_the_constructor_refuses_what_is_not_a_number(est, kw, words):
    args = dict(intrinsics=K, image_size=(1280, 720), camera_height=1.6, estimator=est) | kw
    with pytest.raises(StreamInputError, match=words):
        OnlineEstimator(**args)


def test_the_constructor_takes_numpy_numbers_and_whole_floats(est):
    o = OnlineEstimator(K, np.array([1280.0, 720.0]), np.float32(1.6),
                        pedestrian_height=np.float64(1.7), estimator=est)
    assert o.camera.image_size.tolist() == [1280, 720] and o.camera.camera_height == \
        pytest.approx(1.6)


def test_an_estimator_cannot_be_pickled_or_copied(est):
    o = OnlineEstimator(K, (1280, 720), 1.6, refine=False, estimator=est)
    o.update(GOOD, 0.0)
    for how in (pickle.dumps, copy.deepcopy, copy.copy):
        with pytest.raises(StreamCopyError, match=r"^an OnlineEstimator cannot be pickled or "
                           r"copied \(its GTSAM graph holds Python callbacks\); to start over "
                           r"call reset\(\), or build a new estimator") as got:
            how(o)
        assert isinstance(got.value, TypeError) and "\n" not in str(got.value)
    assert o.update(GOOD, 0.4).keyframe  # still the same estimator, going on


def test_the_gap_warning_says_stamps_are_seconds(est):
    o = OnlineEstimator(K, (1280, 720), 1.6, refine=False, estimator=est)
    o.update(GOOD, 0)
    with pytest.warns(StreamGapWarning, match=r"frame at 40 s comes 39\.60 s .*\(timestamps "
                      r"are in seconds: stamps in milliseconds make every step a gap\)$"):
        o.update(GOOD, 40)  # 40 ms meant
