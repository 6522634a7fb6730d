"""Checkpoint files: the same save gives the same bytes wherever it goes (torch.save once
wrote the random temporary file's name into the zip, so every rewrite changed the sha256
that smooth --skip-existing compares), a failed write is an OSError naming the file and
leaves the old one as it was, and old checkpoints still load."""

import hashlib
import subprocess
import sys
import zipfile
from pathlib import Path

import torch

from hybrid_vb.estimator import DEFAULT_CHECKPOINT
from hybrid_vb.model.checkpoint import build_model, load_checkpoint, save_checkpoint
from hybrid_vb.model.config import ModelConfig, TrainConfig

ROOT = Path(__file__).resolve().parents[1]


def _sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_two_saves_of_the_same_model_are_byte_identical(tmp_path):
    torch.manual_seed(0)
    cfg = TrainConfig(model=ModelConfig(d_model=16))
    net = build_model(cfg.model)
    a, b = tmp_path / "a.pt", tmp_path / "sub" / "other_name.pt"
    for path in (a, b):
        save_checkpoint(path, net, cfg, calibration={"x": 1}, meta={"step": 3})
    assert _sha(a) == _sha(b)
    assert all(n.startswith("archive/") for n in zipfile.ZipFile(a).namelist())
    save_checkpoint(a, net, cfg, calibration={"x": 1}, meta={"step": 3})  # a rewrite
    assert _sha(a) == _sha(b)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp left


def test_an_old_checkpoint_loads_and_resaves_reproducibly(tmp_path):
    # the shipped files still carry their temporary folder names; they load as before
    names = zipfile.ZipFile(DEFAULT_CHECKPOINT).namelist()
    assert not names[0].startswith("archive/")
    model, cfg, calib, meta = load_checkpoint(DEFAULT_CHECKPOINT, plain=True)
    for p in (tmp_path / "x.pt", tmp_path / "y.pt"):
        save_checkpoint(p, model, cfg, calibration=calib, meta=meta)
    assert _sha(tmp_path / "x.pt") == _sha(tmp_path / "y.pt")
    again = load_checkpoint(tmp_path / "x.pt", plain=True)[0]
    for k, v in model.state_dict().items():
        assert torch.equal(v, again.state_dict()[k])


def test_a_write_that_fails_is_an_oserror_naming_the_file_and_keeps_the_old_one(tmp_path):
    # a file-size limit makes the real write fail part-way (as a full disk does); torch's zip
    # writer said only 'RuntimeError: [enforce fail at inline_container.cc] unexpected pos'
    out = tmp_path / "m.pt"
    out.write_bytes(b"the old one")
    code = f"""
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))
from hybrid_vb.model.checkpoint import build_model, save_checkpoint
from hybrid_vb.model.config import TrainConfig
cfg = TrainConfig()
try:
    save_checkpoint({str(out)!r}, build_model(cfg.model), cfg)
except OSError as exc:
    print(type(exc).__name__, exc.filename, exc.strerror)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin",
                            "PYTHONDONTWRITEBYTECODE": "1"}, timeout=120)
    assert r.stdout.strip() == f"OSError {out} File too large", (r.stdout, r.stderr)
    assert out.read_bytes() == b"the old one"
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]
