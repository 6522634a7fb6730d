"""sequence.npz / result.npz validation: each rule gives one line naming the key (and frame)."""

import zipfile
from pathlib import Path

import numpy as np
import pytest

from hybrid_vb.errors import FormatError
from hybrid_vb.npzio import read_npz, write_npz
from hybrid_vb.sequence import (
    Result,
    Sequence,
    load_result,
    load_sequence,
    save_result,
    save_sequence,
)


def valid_arrays(T=4, N=3):
    rng = np.random.default_rng(7)
    boxes = np.empty((T, N, 4))
    boxes[..., :2] = rng.uniform(100, 200, (T, N, 2))
    boxes[..., 2:] = boxes[..., :2] + rng.uniform(5, 50, (T, N, 2))
    if T > 1 and N > 2:
        boxes[1, 2] = np.nan
    gt_pos = rng.uniform(-5, 5, (T, N, 2))
    return {
        "format": np.array("hybrid_vb.sequence/1"),
        "dt": np.array(0.4),
        "intrinsics": np.array([[369.5, 0, 640], [0, 369.5, 360], [0, 0, 1.0]]),
        "image_size": np.array([1280, 720]),
        "camera_height": np.array(1.6),
        "pedestrian_height": np.array(1.7),
        "track_ids": np.arange(N) + 10,
        "boxes": boxes,
        "gt_camera": rng.uniform(-1, 1, (T, 3)),
        "gt_positions": gt_pos,
    }


def write_raw(tmp_path, arrays, name="s.npz"):
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


def test_valid_file_from_another_program_with_extra_keys(tmp_path):
    a = valid_arrays()
    a.update(frame_ids=np.arange(4) * 10, scene=np.array("hotel"), observer_id=np.array(3),
             my_extra=np.ones(5), comment=np.array("written by someone else"))
    seq = load_sequence(write_raw(tmp_path, a))
    assert seq.T == 4 and seq.N == 3 and seq.scene == "hotel" and seq.observer_id == 3
    assert "my_extra" in seq.extras
    assert seq.observed.sum() == 11


def test_save_load_round_trip_and_atomic(tmp_path):
    seq = load_sequence(write_raw(tmp_path, valid_arrays()))
    out = save_sequence(seq, tmp_path / "sub" / "copy.npz")
    back = load_sequence(out)
    np.testing.assert_array_equal(back.boxes, seq.boxes)
    np.testing.assert_array_equal(back.gt_camera, seq.gt_camera)
    assert not list((tmp_path / "sub").glob("*.tmp"))


def test_write_is_deterministic(tmp_path):
    a = valid_arrays()
    write_npz(tmp_path / "a.npz", a)
    write_npz(tmp_path / "b.npz", a)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()


def test_failed_write_keeps_previous_file(tmp_path):
    target = tmp_path / "keep.npz"
    write_npz(target, {"x": np.ones(3)})
    before = target.read_bytes()
    with pytest.raises(ValueError):
        write_npz(target, {"x": np.array([{"a": 1}], dtype=object)})
    assert target.read_bytes() == before
    assert not list(tmp_path.glob("*.tmp"))


def _expect(tmp_path, arrays, *needles):
    with pytest.raises(FormatError) as e:
        load_sequence(write_raw(tmp_path, arrays))
    msg = str(e.value)
    assert "\n" not in msg
    for n in needles:
        assert n in msg, msg
    return msg


@pytest.mark.parametrize("key", ["format", "dt", "intrinsics", "image_size", "camera_height",
                                 "pedestrian_height", "track_ids", "boxes"])
def test_missing_required_key(tmp_path, key):
    a = valid_arrays()
    del a[key]
    _expect(tmp_path, a, f"'{key}'", "missing")


def test_nan_intrinsics(tmp_path):
    a = valid_arrays()
    a["intrinsics"][0, 2] = np.nan
    _expect(tmp_path, a, "'intrinsics'", "non-finite")


def test_inverted_box_names_frame_and_track(tmp_path):
    a = valid_arrays()
    a["boxes"][2, 1, 2] = a["boxes"][2, 1, 0] - 1.0
    _expect(tmp_path, a, "'boxes'", "frame 2", "track 1", "id 11", "inverted")


def test_partial_nan_box(tmp_path):
    a = valid_arrays()
    a["boxes"][3, 0, 1] = np.nan
    _expect(tmp_path, a, "'boxes'", "frame 3", "track 0")


def test_infinite_box(tmp_path):
    a = valid_arrays()
    a["boxes"][0, 0, 3] = np.inf
    _expect(tmp_path, a, "'boxes'", "frame 0", "infinite")


@pytest.mark.parametrize("key,value", [
    ("boxes", np.zeros((4, 3, 3))),
    ("boxes", np.zeros((4, 2, 4))),
    ("intrinsics", np.eye(4)),
    ("gt_camera", np.zeros((3, 3))),
    ("gt_positions", np.zeros((4, 3, 3))),
    ("image_size", np.array([1280, 720, 3])),
    ("dt", np.array([0.4])),
])
def test_wrong_shape(tmp_path, key, value):
    a = valid_arrays()
    a[key] = value
    _expect(tmp_path, a, f"'{key}'", "shape")


def test_wrong_dtype(tmp_path):
    a = valid_arrays()
    a["image_size"] = np.array([1280.0, 720.0])
    _expect(tmp_path, a, "'image_size'", "integer")
    a = valid_arrays()
    a["boxes"] = a["boxes"].astype(str)
    _expect(tmp_path, a, "'boxes'", "dtype")


def test_pickled_object_array(tmp_path):
    a = valid_arrays()
    a["boxes"] = np.array([{"evil": 1}], dtype=object)
    _expect(tmp_path, a, "'boxes'", "pickled")


def test_single_frame(tmp_path):
    a = valid_arrays(T=1)
    a["gt_camera"] = a["gt_camera"][:1]
    _expect(tmp_path, a, "'boxes'", "T >= 2")


def test_not_an_npz(tmp_path):
    p = tmp_path / "junk.npz"
    p.write_text("this is not a zip file\n")
    with pytest.raises(FormatError, match=r"not a \.npz archive \(not a zip archive\)$"):
        load_sequence(p)  # not numpy's "pickled (object) data", which misleads
    (tmp_path / "zero.npz").write_bytes(b"")
    with pytest.raises(FormatError, match=r"\(an empty file\)$"):
        load_sequence(tmp_path / "zero.npz")
    p2 = tmp_path / "arr.npz"
    with open(p2, "wb") as fh:
        np.save(fh, np.ones(3))
    with pytest.raises(FormatError, match="not a .npz"):
        load_sequence(p2)
    p3 = tmp_path / "zip.npz"
    with zipfile.ZipFile(p3, "w") as zf:
        zf.writestr("boxes.npy", b"garbage")
    with pytest.raises(FormatError):
        load_sequence(p3)
    with pytest.raises(FormatError, match="no such file"):
        load_sequence(tmp_path / "absent.npz")
    (tmp_path / "folder.npz").mkdir()
    with pytest.raises(FormatError, match="folder.npz: is a folder, not a .npz file$"):
        load_result(tmp_path / "folder.npz")


def test_other_value_rules(tmp_path):
    a = valid_arrays()
    a["format"] = np.array("something/2")
    _expect(tmp_path, a, "'format'")
    a = valid_arrays()
    a["dt"] = np.array(-0.4)
    _expect(tmp_path, a, "'dt'", "> 0")
    a = valid_arrays()
    a["track_ids"] = np.array([1, 1, 2])
    _expect(tmp_path, a, "'track_ids'", "unique")
    a = valid_arrays()
    a["intrinsics"][0, 1] = 3.0
    _expect(tmp_path, a, "'intrinsics'", "skew")
    a = valid_arrays()
    a["gt_positions"][0, 0, 1] = np.nan  # NaN in y only
    _expect(tmp_path, a, "'gt_positions'", "frame 0", "track 0", "some but not all")
    a = valid_arrays()
    a["gt_positions"][2, 1, 0] = np.inf
    _expect(tmp_path, a, "'gt_positions'", "frame 2", "track 1", "infinite")
    a = valid_arrays()
    a["gt_camera"][1, 2] = np.nan
    _expect(tmp_path, a, "'gt_camera'", "frame 1")


def test_gt_nan_where_observed_is_a_false_track_and_valid(tmp_path):
    a = valid_arrays()
    a["gt_positions"][0, 0] = np.nan  # a box with no person behind it (FORMAT.md)
    a["gt_positions"][1, 2] = np.nan  # unobserved and absent
    seq = load_sequence(write_raw(tmp_path, a))
    assert seq.observed[0, 0] and np.isnan(seq.gt_positions[0, 0]).all()
    back = load_sequence(save_sequence(seq, tmp_path / "copy.npz"))
    np.testing.assert_array_equal(back.gt_positions, seq.gt_positions)


def test_no_tracks_is_valid(tmp_path):
    a = valid_arrays(N=0)
    seq = load_sequence(write_raw(tmp_path, a))
    assert seq.N == 0


def test_without_ground_truth_drops_gt():
    seq = Sequence(dt=0.4, intrinsics=np.eye(3), image_size=np.array([2, 2]), camera_height=1.6,
                   pedestrian_height=1.7, track_ids=np.arange(0), boxes=np.zeros((2, 0, 4)),
                   gt_camera=np.zeros((2, 3)), gt_positions=np.zeros((2, 0, 2)),
                   extras={"gt_heights": np.zeros(0), "render_seed": np.array(1)})
    bare = seq.without_ground_truth()
    assert bare.gt_camera is None and bare.gt_positions is None
    assert "gt_heights" not in bare.extras and "render_seed" in bare.extras


def test_result_round_trip_and_errors(tmp_path):
    T, N = 5, 2
    res = Result(track_ids=np.arange(N), camera=np.zeros((T, 3)), positions=np.zeros((T, N, 2)),
                 camera_cov=np.tile(np.eye(3), (T, 1, 1)),
                 positions_cov=np.tile(np.eye(2), (T, N, 1, 1)), raw_camera=np.zeros((T, 3)),
                 raw_positions=np.zeros((T, N, 2)), protocol="rollout",
                 extras={"refine_failed": np.zeros(T, bool)})
    path = save_result(res, tmp_path / "r.npz")
    back = load_result(path)
    assert back.protocol == "rollout" and back.extras["refine_failed"].shape == (T,)
    arrays = read_npz(path)
    arrays["positions_cov"] = arrays["positions_cov"][:, :, :1]
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(FormatError, match="positions_cov"):
        load_result(tmp_path / "bad.npz")
    bad = Result(**{**res.__dict__, "protocol": "oracle"})
    with pytest.raises(FormatError, match="protocol"):
        save_result(bad, tmp_path / "bad2.npz")


def test_ids_beyond_int64_are_refused_not_wrapped(tmp_path):
    """uint64 ids >= 2^63 would become negative ids through astype(int64): one line instead."""
    a = valid_arrays()
    a["track_ids"] = np.array([1, 2**63, 3], dtype=np.uint64)
    _expect(tmp_path, a, "'track_ids'", "9223372036854775808 (index 1)", "int64 range")
    a["track_ids"] = np.array([1, 2**63 - 1, 3], dtype=np.uint64)  # the largest int64: kept
    assert load_sequence(write_raw(tmp_path, a)).track_ids[1] == 2**63 - 1
    res = dict(read_npz(save_result(_tiny_result(), tmp_path / "r.npz")))
    res["track_ids"] = np.array([2**64 - 1, 0], dtype=np.uint64)
    np.savez(tmp_path / "r.npz", **res)
    with pytest.raises(FormatError, match="key 'track_ids': value 18446744073709551615"):
        load_result(tmp_path / "r.npz")


@pytest.mark.parametrize("key, value", [
    ("observed", np.full((5, 2), np.nan)),  # a float NaN reads as True under astype(bool)
    ("observed", np.ones((5, 2), np.int64)),
    ("keyframe", np.full(5, "yes")),
])
def test_result_observed_and_keyframe_must_be_bool(tmp_path, key, value):
    arrays = _tiny_result().to_arrays()
    arrays[key] = value
    np.savez(tmp_path / "r.npz", **arrays)
    with pytest.raises(FormatError) as err:
        load_result(tmp_path / "r.npz")
    assert str(err.value) == (f"{tmp_path / 'r.npz'}: key '{key}': expected a bool dtype, got "
                              f"{value.dtype}")
    arrays[key] = np.ones(value.shape, bool)
    np.savez(tmp_path / "r.npz", **arrays)
    assert load_result(tmp_path / "r.npz").extras[key].all()


def _tiny_result(T=5, N=2):
    return Result(track_ids=np.arange(N), camera=np.zeros((T, 3)),
                  positions=np.zeros((T, N, 2)), camera_cov=np.tile(np.eye(3), (T, 1, 1)),
                  positions_cov=np.tile(np.eye(2), (T, N, 1, 1)), raw_camera=np.zeros((T, 3)),
                  raw_positions=np.zeros((T, N, 2)), protocol="rollout")


EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples"


def test_first_frames():
    seq = load_sequence(EXAMPLES_DIR / "students_wheel.npz")
    head = seq.first_frames(5)
    assert head.T == 5 and head.N == seq.N and head.odometry.shape == (4, 3)
    np.testing.assert_array_equal(head.boxes, seq.boxes[:5])
    np.testing.assert_array_equal(head.gt_positions, seq.gt_positions[:5])
    np.testing.assert_array_equal(head.frame_ids, seq.frame_ids[:5])
    head.boxes[0] = 0.0  # a copy: the original is untouched
    assert not (seq.boxes[0] == 0.0).all()
    assert seq.first_frames(10_000).T == seq.T
    bare = seq.without_ground_truth().first_frames(3)
    assert bare.gt_camera is None and bare.T == 3
    with pytest.raises(ValueError, match="T must be an integer >= 2"):
        seq.first_frames(1)


def test_result_properties_read_the_documented_extra_keys(tmp_path):
    """Result.rel_positions / rel_positions_cov / raw_*_cov / estimate_kind are the result
    file's keys (None or 'online' where a file has none, as FORMAT.md says)."""
    from pathlib import Path

    from hybrid_vb.sequence import load_result
    from hybrid_vb.smooth import main as smooth_main

    ex = Path(__file__).resolve().parents[1] / "examples" / "hotel_ideal.npz"
    assert smooth_main([str(ex), "--out", str(tmp_path / "on.npz"), "--quiet"]) == 0
    assert smooth_main([str(ex), "--out", str(tmp_path / "off.npz"), "--refine", "off",
                        "--quiet"]) == 0
    on, off = load_result(tmp_path / "on.npz"), load_result(tmp_path / "off.npz")
    assert on.estimate_kind == "batch" and off.estimate_kind == str(off.extras["estimate_kind"])
    assert on.rel_positions.shape == on.positions.shape
    assert on.rel_positions_cov.shape == on.positions_cov.shape
    np.testing.assert_array_equal(on.raw_positions_cov, on.extras["raw_positions_cov"])
    np.testing.assert_array_equal(on.raw_camera_cov, on.extras["raw_camera_cov"])
    assert off.rel_positions is None
    off.extras.pop("estimate_kind")
    assert off.estimate_kind == "online"


def test_another_key_is_kept_and_an_object_array_in_one_refuses_the_file(tmp_path):
    """FORMAT.md: a key the format does not name is kept and not used, unless it holds a
    pickled object array, which refuses the whole file in one line naming the key."""
    a = valid_arrays()
    a["note"] = np.array("taken on a Tuesday")
    seq = load_sequence(write_raw(tmp_path, a))
    assert str(seq.extras["note"]) == "taken on a Tuesday"
    a["obj"] = np.array([{"evil": 1}], dtype=object)
    msg = _expect(tmp_path, a, "key 'obj' holds a pickled object array")
    assert msg.endswith("(refused: files are read with allow_pickle=False)")
    doc = " ".join((Path(__file__).resolve().parents[1] / "docs" / "FORMAT.md").read_text()
                   .split())
    assert "Any other key is ignored" not in doc
    assert ("a key holding a pickled object array refuses the whole file, in one line naming "
            "the key") in doc
