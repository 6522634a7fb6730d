"""scripts/scale_calibration.py: a choice made on val written into a copy of the shipped
checkpoint's calibration, read back the way ``smooth`` reads it."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

import pytest

from hybrid_vb.estimator import DEFAULT_CHECKPOINT, _calibrated_config

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "scale_calibration.py"


_spec = importlib.util.spec_from_file_location("scale_calibration", SCRIPT)
scale_calibration = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(scale_calibration)


class _Run:
    def __init__(self, returncode, stderr):
        self.returncode, self.stderr = returncode, stderr


@pytest.fixture()
def run(monkeypatch, capsys):
    """The script's main with these arguments, in this process: (exit code, stderr)."""
    def go(*args):
        monkeypatch.setattr(sys, "argv", [str(SCRIPT), *map(str, args)])
        code = 0
        try:
            scale_calibration.main()
        except SystemExit as exc:
            code = exc.code
        return _Run(code, capsys.readouterr().err)
    return go


@pytest.fixture()
def copy(tmp_path):
    dst = tmp_path / "model.pt"
    shutil.copy(DEFAULT_CHECKPOINT, dst)
    return dst


def test_sets_the_batchs_huber_pass_and_keeps_the_wheels_own(copy, run):
    before = _calibrated_config(copy, "rollout")
    r = run(copy, "batch_accel_huber", "0.03,2,3", "--set", "--why", "a test")
    assert r.returncode == 0, r.stderr
    cfg = _calibrated_config(copy, "rollout")
    assert cfg.batch_accel_huber == (0.03, 2.0, 3)
    # the wheel path keeps the one it was chosen with (with_full_odometry applies it)
    wheel = before.with_full_odometry().batch_accel_huber
    assert cfg.with_full_odometry().batch_accel_huber == wheel
    assert cfg.accel_sigma == before.accel_sigma  # nothing else moved


def test_scales_a_number_field(copy, run):
    before = _calibrated_config(copy, "rollout").accel_sigma
    r = run(copy, "accel_sigma", "0.5", "--why", "a test")
    assert r.returncode == 0, r.stderr
    assert _calibrated_config(copy, "rollout").accel_sigma == pytest.approx(0.5 * before)


@pytest.mark.parametrize("value", ["0.025,1.5", "0.025,-1,2", "0.025,1.5,1.5", "a,b,c"])
def test_a_bad_huber_value_is_a_one_line_error(copy, value, run):
    r = run(copy, "batch_accel_huber", value, "--set", "--why", "a test")
    assert r.returncode == 2
    assert "batch_accel_huber" in r.stderr.strip().splitlines()[-1]
    assert "Traceback" not in r.stderr


def test_a_bad_factor_is_a_one_line_error(copy, run):
    r = run(copy, "accel_sigma", "half", "--why", "a test")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "not a number" in r.stderr.strip().splitlines()[-1]
