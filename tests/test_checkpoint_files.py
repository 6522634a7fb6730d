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


def _tiny_blob(tmp_path):
    cfg = TrainConfig(model=ModelConfig(d_model=16))
    save_checkpoint(tmp_path / "good.pt", build_model(cfg.model), cfg,
                    calibration={"smoother": {"pixel_sigma": 2.0}}, meta={"step": 1})
    return torch.load(tmp_path / "good.pt", weights_only=True)


def _with(blob, key, **changes):
    """``blob`` with ``changes`` in its ``key`` ('config', 'config.model'), or ``key``
    replaced by ``changes['value']``."""
    import copy

    b = copy.deepcopy(blob)
    if "value" in changes:
        b[key] = changes["value"]
        return b
    d = b
    for k in key.split("."):
        d = d[k]
    d.update(changes)
    return b


def test_checkpoint_defects_are_one_line_errors_naming_the_file(tmp_path):
    """Each escaped load_checkpoint as a traceback (through train --init, calibration, bench,
    evaluate, smooth) or said a line without the file or the tensor."""
    import pytest

    from hybrid_vb.errors import ConfigError

    blob = _tiny_blob(tmp_path)
    wrong = {k: torch.zeros(3) if v.ndim == 1 else v for k, v in blob["state_dict"].items()}
    nan = {k: v.clone() for k, v in blob["state_dict"].items()}
    nan["ego_head.0.weight"][2, 1] = float("nan")  # loaded silently; smooth then said the
    n_w = nan["ego_head.0.weight"].numel()  # input file's estimate diverged
    cases = {
        "nan_weight": (_with(blob, "state_dict", value=nan),
                       f"weights hold non-finite values (ego_head.0.weight: 1 of {n_w} entries "
                       "NaN or inf; a damaged file?)"),
        "scale0": (_with(blob, "config.model", position_scale=0.0),
                   "its training config is malformed: model.position_scale=0.0 (must be a "
                   "finite number > 0)"),
        "keep0": (_with(blob, "config.model", keep_frames=0),
                  "its training config is malformed: model.keep_frames=0 (must be >= 1)"),
        "keep-3_dropout": (_with(blob, "config.model", keep_frames=-3, dropout=1.5),
                           "its training config is malformed: model.keep_frames=-3 (must be >= "
                           "1), model.dropout=1.5 (must be >= 0 and < 1)"),
        "calib_str": (_with(blob, "calibration", value="x"),
                      "its 'calibration' is a str, not a dict"),
        "meta_list": (_with(blob, "meta", value=[1]), "its 'meta' is a list, not a dict"),
        "heads5": (_with(blob, "config.model", n_heads=5),
                   "its model config builds no network (embed_dim must be divisible by "
                   "num_heads)"),
        "dmodel_str": (_with(blob, "config.model", d_model="32"),
                       "its training config is malformed: model.d_model='32' (not int)"),
        "lr_bool": (_with(blob, "config", lr=True, max_steps=2.5),
                    "its training config is malformed: lr=True (not float), max_steps=2.5 "
                    "(not int)"),
        "model_str": (_with(blob, "config", model="x"),
                      "its training config is missing or malformed (TypeError: its 'model' "
                      "is a str, not a dict)"),
        "smoother_str": (_with(blob, "calibration", value={"smoother": "x"}),
                         "its calibration's 'smoother' is a str, not a dict"),
        "kind_foo": (_with(blob, "config.model", kind="foo"),
                     "unknown model kind 'foo' in its config (viewbirdiformer or transmotion "
                     "expected)"),
        "sizes": (_with(blob, "state_dict", value=wrong), "weights do not fit the config ("),
    }
    for name, (b, said) in cases.items():
        ck = tmp_path / f"{name}.pt"
        torch.save(b, ck)
        with pytest.raises(ConfigError) as err:
            load_checkpoint(ck, name="--checkpoint")
        msg = str(err.value)
        assert msg.startswith(f"--checkpoint {ck}: {said}") and "\n" not in msg, (name, msg)
    # a size mismatch names the first tensor and both shapes, not only torch's first line
    ck = tmp_path / "sizes.pt"
    with pytest.raises(ConfigError, match=r"weights do not fit the config \(\S+: shape \[3\] in "
                       r"the file, \[\d+\] in the model its config builds; and \d+ more "
                       r"problems\)$"):
        load_checkpoint(ck)


def test_unknown_fields_warn_and_a_missing_required_field_is_an_error(tmp_path, capsys):
    import pytest

    from hybrid_vb.errors import ConfigError

    blob = _tiny_blob(tmp_path)
    ck = tmp_path / "newer.pt"
    b = _with(blob, "config", new_field=1)
    b["config"]["model"]["wider"] = 2
    b["calibration"]["smoother"]["later"] = 3
    torch.save(b, ck)
    load_checkpoint(ck)
    load_checkpoint(ck)  # once per file, however often a command loads it
    assert capsys.readouterr().err == (
        f"warning: --checkpoint {ck}: holds fields this version of hybrid_vb does not know, "
        "ignored: new_field, model.wider, calibration.smoother.later (written by another "
        "version?)\n")
    old = tmp_path / "old.pt"  # an older checkpoint's missing fields take their defaults ...
    b = copy_without(blob, "scene", "ema")
    torch.save(b, old)
    assert load_checkpoint(old)[1].scene == "hotel"
    assert capsys.readouterr().err == ""
    with pytest.raises(ConfigError, match=r"^" + f"{old}: its training config has no scene"):
        load_checkpoint(old, name="", require=("scene", "split"))  # ... unless required


def copy_without(blob, *keys):
    import copy

    b = copy.deepcopy(blob)
    for k in keys:
        del b["config"][k]
    return b


def test_the_commands_say_a_defect_in_one_line(tmp_path, capsys):
    from hybrid_vb.bench import main as bench_main
    from hybrid_vb.calibration.cli import main as calibration_main
    from hybrid_vb.train import main as train_main

    blob = _tiny_blob(tmp_path)
    heads = tmp_path / "heads5.pt"
    torch.save(_with(blob, "config.model", n_heads=5), heads)
    assert train_main(["--scene", "hotel", "--split", "intra", "--out", str(tmp_path / "m.pt"),
                       "--init", str(heads), "--steps", "1"]) == 2
    assert capsys.readouterr().err == (f"error: --init {heads}: its model config builds no "
                                       "network (embed_dim must be divisible by num_heads)\n")
    cal = tmp_path / "cal.pt"
    torch.save(_with(blob, "calibration", value={"smoother": "x"}), cal)
    assert calibration_main([str(cal), "--only", "drift"]) == 2
    assert capsys.readouterr().err == (f"error: {cal}: its calibration's 'smoother' is a str, "
                                       "not a dict (recalibrate it: python -m "
                                       "hybrid_vb.calibration)\n")
    noscene = tmp_path / "noscene.pt"  # calibration once rendered hotel's val part for it
    torch.save(copy_without(blob, "scene"), noscene)
    assert calibration_main([str(noscene)]) == 2
    assert capsys.readouterr().err.startswith(f"error: {noscene}: its training config has no "
                                              "scene")
    meta = tmp_path / "meta.pt"
    torch.save(_with(blob, "meta", value=[1]), meta)
    assert bench_main(["--checkpoint", str(meta), "--only-stream", "--out",
                       str(tmp_path / "b")]) == 2
    assert capsys.readouterr().err == (f"error: --checkpoint {meta}: its 'meta' is a list, not "
                                       "a dict\n")
    # smooth --skip-existing reads the calibration before the model's load: it raised
    # AttributeError: 'str' object has no attribute 'items'
    from hybrid_vb.smooth import main as smooth_main

    ex = ROOT / "examples" / "hotel_ideal.npz"
    assert smooth_main([str(ex), "--checkpoint", str(cal), "--out", str(tmp_path / "o.npz"),
                        "--skip-existing", "--quiet"]) == 2
    assert capsys.readouterr().err == (f"error: --checkpoint {cal}: its calibration's "
                                       "'smoother' is a str, not a dict (recalibrate it: "
                                       "python -m hybrid_vb.calibration)\n")
    # NaN weights loaded, and smooth blamed the input: "examples/...: the estimate diverged
    # (camera not finite from frame 1); nothing written"
    nan = tmp_path / "nan.pt"
    b = _with(blob, "state_dict", value={k: v.clone() for k, v in blob["state_dict"].items()})
    b["state_dict"]["ped_head.2.bias"][1] = float("nan")
    torch.save(b, nan)
    assert smooth_main([str(ex), "--checkpoint", str(nan), "--refine", "off", "--out",
                        str(tmp_path / "n.npz"), "--quiet"]) == 2
    assert capsys.readouterr().err == (f"error: --checkpoint {nan}: weights hold non-finite "
                                       "values (ped_head.2.bias: 1 of 4 entries NaN or inf; a "
                                       "damaged file?)\n")
    assert not (tmp_path / "n.npz").exists()
