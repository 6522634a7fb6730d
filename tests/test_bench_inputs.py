"""bench --only-inputs runs and times what it says: each correction undoes its forward model
(no timing is asserted: speed is the benchmark's job, not a unit test's)."""

import json

import numpy as np
import pytest

from hybrid_vb import geometry as geo
from hybrid_vb.bench import main as bench_main
from hybrid_vb.bench_inputs import CASES, input_corrections
from hybrid_vb.data.render import CameraConfig


def test_each_timed_correction_undoes_its_camera():
    K = CameraConfig().intrinsics()
    rng = np.random.default_rng(1)
    boxes = geo.box_from_ground(np.c_[rng.uniform(2, 15, 20), rng.uniform(-4, 4, 20)], 1.7,
                                0.5, 1.6, K)
    for name, forward, correct in CASES:
        recorded = forward(boxes, K)
        assert np.abs(recorded - boxes).max() > 1.0, name
        np.testing.assert_allclose(correct(recorded, K), boxes, atol=1e-6, err_msg=name)


def test_the_command_writes_its_table(tmp_path, capsys):
    rows = input_corrections(n_boxes=(3,), repeats=2)
    assert [r["case"] for r in rows] == [c[0] for c in CASES]
    assert all(0 < r["median_ms"] <= r["p95_ms"] for r in rows)
    assert bench_main(["--only-inputs", "--out", str(tmp_path)]) == 0
    assert "| correction | N boxes |" in capsys.readouterr().out
    report = json.loads((tmp_path / "bench_inputs.json").read_text())
    assert len(report["rows"]) == 3 * len(CASES)
    assert (tmp_path / "bench_inputs.md").read_text().startswith("Machine: ")


def test_counts_that_time_nothing_are_refused_in_one_line(tmp_path, capsys):
    """--frames 0 (or fewer frames than the window used to be) once ended in an IndexError
    from numpy's percentile; every count is checked before the minutes of measuring."""
    for args in (["--frames", "0"], ["--windows", "0", "5"], ["--stream-frames", "0"]):
        with pytest.raises(SystemExit) as exc:
            bench_main([*args, "--out", str(tmp_path)])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert args[0] in err and "Traceback" not in err
