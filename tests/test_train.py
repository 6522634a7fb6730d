"""Training: a short run writes a loadable checkpoint with its config and time; a non-finite
loss stops with a clear message; the CLI refuses bad arguments in one line."""

import json
import math
from pathlib import Path

import pytest
import torch
from capped_writes import run_capped  # tests/capped_writes.py

from hybrid_vb import train as T
from hybrid_vb.data.render import RenderConfig, render_scene
from hybrid_vb.model import ModelConfig, TrainConfig, load_checkpoint


@pytest.fixture(scope="module")
def tiny():
    seqs = [s for s in render_scene("hotel", "intra", "val", RenderConfig(condition="noisy"))
            if s.N > 1]
    return seqs[:6], seqs[6:9]


def test_short_training_writes_a_checkpoint(tmp_path, tiny):
    cfg = TrainConfig(max_steps=30, eval_every=15, batch_frames=16, model=ModelConfig())
    out = tmp_path / "m.pt"
    summary = T.train(cfg, out, quiet=True, train_seqs=tiny[0], val_seqs=tiny[1],
                      log=lambda m: None)
    assert summary["steps"] == 30 and len(summary["history"]) == 2
    model, cfg2, _, meta = load_checkpoint(out)
    assert cfg2.max_steps == 30 and meta["steps"] == 30 and meta["train_minutes"] > 0
    assert meta["subset"] and meta["train_sequences"] == 6  # given sequences: a subset, said
    assert math.isfinite(meta["val"]["os_dx"])
    blob = torch.load(out, weights_only=True)
    assert set(blob) >= {"state_dict", "config", "calibration", "meta", "format"}


def test_non_finite_loss_stops_with_a_message(tmp_path, tiny, monkeypatch):
    orig = T.Criterion.__call__

    def nan_loss(self, out, batch, frac=1.0):
        losses = orig(self, out, batch, frac)
        losses["total"] = losses["total"] * float("nan")
        return losses

    monkeypatch.setattr(T.Criterion, "__call__", nan_loss)
    cfg = TrainConfig(max_steps=5, eval_every=5, batch_frames=8)
    with pytest.raises(T.NonFiniteLoss, match="non-finite loss at step 1"):
        T.train(cfg, tmp_path / "m.pt", quiet=True, train_seqs=tiny[0], val_seqs=tiny[1])


def test_cli_bad_arguments(tmp_path, capsys):
    assert T.main(["--scene", "hotel", "--split", "intra", "--out", str(tmp_path / "x.pt"),
                   "--steps", "0"]) == 2
    assert "--steps" in capsys.readouterr().err
    assert T.main(["--scene", "all", "--split", "cross", "--out", str(tmp_path / "x.pt"),
                   "--steps", "1"]) == 2
    assert "--scene all" in capsys.readouterr().err
    for bad, said in ((["--eval-every", "0"], "--eval-every must be a positive integer, got 0"),
                      (["--minutes", "-1"], "--minutes must be positive, got -1")):
        # once a ZeroDivisionError / a run
        assert T.main(["--scene", "hotel", "--split", "intra", "--out", str(tmp_path / "x.pt"),
                       *bad]) == 2
        assert said in capsys.readouterr().err
    assert T.main(["--scene", "hotel", "--split", "intra", "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err  # before the training, not after it
    for name in ("x.npz", "x"):  # a checkpoint that no --checkpoint user would look for
        assert T.main(["--scene", "hotel", "--split", "intra", "--out", str(tmp_path / name)]) == 2
        assert capsys.readouterr().err == (
            f"error: --out {tmp_path / name}: a checkpoint's name ends in .pt (or .pth); e.g. "
            f"--out {tmp_path / 'x.pt'}\n")
        assert not (tmp_path / name).exists()


def test_an_existing_out_or_loss_log_is_refused_unless_overwrite(tmp_path, capsys):
    # the first validation writes --out: a run started by mistake would replace a trained,
    # calibrated model minutes in
    for name in ("--out", "--loss-log"):
        old = tmp_path / f"old{name}.pt"
        old.write_text("an earlier run's")
        argv = ["--scene", "hotel", "--split", "intra", "--out", str(tmp_path / "x.pt"),
                "--loss-log", str(tmp_path / "x.jsonl"), "--steps", "1"]
        argv[argv.index(name) + 1] = str(old)
        assert T.main(argv) == 2
        err = capsys.readouterr().err
        assert err == (f"error: {name} {old}: exists (an earlier run's?); pass --overwrite to "
                       "replace it, or give another path\n")
        assert old.read_text() == "an earlier run's"
        # --overwrite passes that check: the next one (--max-sequences) answers instead
        assert T.main(argv + ["--overwrite", "--max-sequences", "0"]) == 2
        assert "--max-sequences must be positive" in capsys.readouterr().err
        assert old.read_text() == "an earlier run's"


def test_a_batch_moves_to_a_device_whole(tiny):
    from hybrid_vb.model.dataset import FrameDataset

    ds = FrameDataset(tiny[0], ModelConfig().keep_frames, False)
    batch = ds.batch(torch.arange(8).numpy())
    moved = T._to_device(batch, torch.device("meta"))  # where every tensor goes, no GPU needed
    tensors = [v for k, v in moved.items() if torch.is_tensor(v)]
    tensors += [v for v in moved["inputs"].__dict__.values() if torch.is_tensor(v)]
    assert tensors and all(v.device.type == "meta" for v in tensors)
    assert set(moved) == set(batch) and type(moved["inputs"]) is type(batch["inputs"])


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the no-GPU message")
def test_cuda_without_a_gpu_is_a_one_line_error(tmp_path, capsys):
    rc = T.main(["--scene", "hotel", "--split", "intra", "--out", str(tmp_path / "m.pt"),
                 "--device", "cuda", "--steps", "1"])
    assert rc == 2 and "--device cuda: this torch build sees no CUDA device" in \
        capsys.readouterr().err


ARGV = ["--scene", "hotel", "--split", "intra", "--steps", "2", "--batch", "8", "--quiet"]


@pytest.fixture
def no_render(monkeypatch):
    """Rendering fails the test: every refusal below comes before any data is rendered."""
    def render(cfg, part):
        raise AssertionError("data rendered before the arguments were checked")

    monkeypatch.setattr(T, "part_sequences", render)


@pytest.mark.parametrize("bad,said", [
    (["--threads", "0"], "--threads must be a positive integer, got 0"),
    (["--threads", "-1"], "--threads must be a positive integer, got -1"),
    (["--steps", "0"], "--steps must be a positive integer, got 0"),
    (["--batch", "0"], "--batch must be a positive integer, got 0"),
    (["--bptt-batch", "0"], "--bptt-batch must be a positive integer, got 0"),
    (["--bptt-refresh", "-2"], "--bptt-refresh must be a positive integer, got -2"),
    (["--lr", "-1"], "--lr must be a positive finite number, got -1"),
    (["--lr", "nan"], "--lr must be a positive finite number, got nan"),
    (["--lr", "inf"], "--lr must be a positive finite number, got inf"),
    (["--seed", "-1"], "--seed must be in [0, 2^64), got -1"),
    (["--seed", str(2 ** 64)], f"--seed must be in [0, 2^64), got {2 ** 64}"),
    (["--camera-seed", "-1", "--cameras", "1"], "--camera-seed must be >= 0, got -1"),
    (["--cameras", "-1"], "--cameras must be >= 0, got -1"),
    (["--bptt", "-1"], "--bptt must be >= 0, got -1"),
    (["--rollout-mix", "2"], "--rollout-mix must be a share in [0, 1], got 2"),
    (["--rollout-mix", "-1"], "--rollout-mix must be a share in [0, 1], got -1"),
    (["--rollout-mix", "nan"], "--rollout-mix must be a share in [0, 1], got nan"),
    (["--bptt-weight", "-1"], "--bptt-weight must be a finite number >= 0, got -1"),
    (["--bptt-ped-weight", "-0.5"], "--bptt-ped-weight must be a finite number >= 0, got -0.5"),
    (["--ema", "1"], "--ema must be in [0, 1) (0: off), got 1"),
    (["--ema", "nan"], "--ema must be in [0, 1) (0: off), got nan"),
    (["--minutes", "nan"], "--minutes must be positive, got nan"),
    (["--max-sequences", "-1"], "--max-sequences must be positive (leave it out for all), got -1"),
    (["--bptt", "3", "--model", "transmotion"],
     "--bptt needs a model that predicts the camera (viewbirdiformer)"),
    # TransMotion has no rollout: both were ignored without a word
    (["--model", "transmotion", "--select", "rollout"],
     "--select rollout needs a model that rolls out the camera (viewbirdiformer); "
     "TransMotion is chosen on one-step dx"),
    (["--model", "transmotion", "--rollout-mix", "0.5"],
     "--rollout-mix needs a model that rolls out the camera (viewbirdiformer); TransMotion "
     "trains on the true states"),
])
def test_each_bad_value_is_named_before_any_rendering(tmp_path, capsys, no_render, bad, said):
    out = tmp_path / "m.pt"
    assert T.main(ARGV + ["--out", str(out), *bad]) == 2
    assert capsys.readouterr().err == f"error: {said}\n"
    assert not out.exists()


def test_an_init_of_another_model_is_refused_before_any_rendering(tmp_path, capsys, no_render):
    from hybrid_vb.model.checkpoint import build_model, save_checkpoint

    init = tmp_path / "small.pt"
    small = ModelConfig(d_model=16)
    torch.manual_seed(0)  # its weights: seeded
    save_checkpoint(init, build_model(small), TrainConfig(model=small))
    assert T.main(ARGV + ["--out", str(tmp_path / "m.pt"), "--init", str(init)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --init {init}: its model differs") and err.count("\n") == 1


@pytest.mark.parametrize("max_sequences", [None, 2])
def test_subset_is_said_only_with_max_sequences(tmp_path, tiny, monkeypatch, max_sequences):
    # every run once recorded subset=True: the sequences train() renders itself were counted
    # as given ones
    monkeypatch.setattr(T, "part_sequences", lambda cfg, part: list(
        tiny[0] if part == "train" else tiny[1]))
    out = tmp_path / "m.pt"
    extra = [] if max_sequences is None else ["--max-sequences", str(max_sequences)]
    assert T.main(ARGV + ["--out", str(out), *extra]) == 0
    meta = load_checkpoint(out)[3]
    assert meta["subset"] is (max_sequences is not None)
    assert meta["train_sequences"] == (len(tiny[0]) if max_sequences is None else 2)


def _interrupt_at(monkeypatch, at_step):
    calls = []
    orig = T.Criterion.__call__

    def call(self, out, batch, frac=1.0):
        calls.append(1)
        if len(calls) == at_step:
            raise KeyboardInterrupt
        return orig(self, out, batch, frac)

    monkeypatch.setattr(T.Criterion, "__call__", call)


def test_ctrl_c_says_what_was_kept(tmp_path, tiny, monkeypatch, capsys):
    monkeypatch.setattr(T, "part_sequences", lambda cfg, part: list(
        tiny[0] if part == "train" else tiny[1]))
    out = tmp_path / "m.pt"
    argv = ARGV + ["--out", str(out), "--steps", "5", "--eval-every", "2"]
    _interrupt_at(monkeypatch, 1)  # before the first validation: nothing written
    assert T.main(argv) == 130
    assert capsys.readouterr().err == "interrupted; no checkpoint was written yet\n"
    assert not out.exists()
    _interrupt_at(monkeypatch, 4)  # after the validation of step 2
    assert T.main(argv) == 130
    assert capsys.readouterr().err == (f"interrupted; the best checkpoint so far is kept: "
                                       f"{out} (step 2)\n")
    assert load_checkpoint(out)[3]["step"] == 2
    _interrupt_at(monkeypatch, 1)  # --overwrite: the earlier file stays until a validation
    assert T.main(argv + ["--overwrite"]) == 130
    assert capsys.readouterr().err == ("interrupted; no checkpoint was written yet (the "
                                       f"existing {out} is left as it was)\n")
    assert load_checkpoint(out)[3]["step"] == 2
    # ... and so does its --loss-log (it was truncated at the start, the message said it was
    # left as it was)
    old_log = tmp_path / "m.jsonl"
    old_log.write_text("the earlier run's log\n")
    _interrupt_at(monkeypatch, 1)
    assert T.main(argv + ["--overwrite", "--loss-log", str(old_log)]) == 130
    assert capsys.readouterr().err == ("interrupted; no checkpoint was written yet (the "
                                       f"existing {out} and {old_log} are left as they were)\n")
    assert old_log.read_text() == "the earlier run's log\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.jsonl", "m.pt"]  # no temp left
    _interrupt_at(monkeypatch, 4)  # past the first checkpoint: the new log replaces the old
    assert T.main(argv + ["--overwrite", "--loss-log", str(old_log)]) == 130
    capsys.readouterr()
    lines = old_log.read_text().splitlines()
    assert [json.loads(x)["step"] for x in lines] == [1, 2, 3]


@pytest.fixture
def tiny_parts(monkeypatch, tiny):
    monkeypatch.setattr(T, "part_sequences", lambda cfg, part: list(
        tiny[0] if part == "train" else tiny[1]))


DIVERGE = ARGV + ["--lr", "1e30", "--steps", "1", "--no-reproj-loss"]  # val score NaN


def test_no_finite_validation_score_writes_nothing(tmp_path, tiny_parts, capsys):
    # with --overwrite the final meta rewrite reloaded the OLD --out and saved its weights
    # under the new config, exit 0; without it: "--checkpoint fresh.pt: no such file"
    fresh = tmp_path / "new" / "fresh.pt"
    assert T.main(DIVERGE + ["--out", str(fresh)]) == 3
    assert capsys.readouterr().err == ("error: no validation score was finite (1 validation, "
                                       "the last at step 1: score nan); no checkpoint written; "
                                       "lower --lr or check the data\n")
    assert not (tmp_path / "new").exists()  # nor the folder made for it
    old, log = tmp_path / "old.pt", tmp_path / "old.jsonl"
    assert T.main(ARGV + ["--out", str(old)]) == 0
    capsys.readouterr()
    before = old.read_bytes()
    log.write_text("old log\n")
    assert T.main(DIVERGE + ["--out", str(old), "--loss-log", str(log), "--overwrite"]) == 3
    assert capsys.readouterr().err == (
        "error: no validation score was finite (1 validation, the last at step 1: score nan); "
        f"no checkpoint written (the existing {old} and {log} left as they were); lower --lr "
        "or check the data\n")
    assert old.read_bytes() == before and log.read_text() == "old log\n"


def test_every_save_holds_the_runs_record(tmp_path, tiny_parts, monkeypatch, capsys):
    # subset / steps / train_minutes reached the meta only in the final rewrite: an
    # interrupted run's checkpoint had none of them
    out = tmp_path / "m.pt"
    _interrupt_at(monkeypatch, 4)
    assert T.main(ARGV + ["--out", str(out), "--steps", "5", "--eval-every", "2",
                          "--max-sequences", "2"]) == 130
    capsys.readouterr()
    meta = load_checkpoint(out)[3]
    assert meta["step"] == 2 and meta["steps"] == 2 and meta["stopped_by"] is None
    assert meta["subset"] is True and meta["train_sequences"] == 2
    assert meta["train_minutes"] > 0 and meta["train_frames"] > 0


def test_a_budget_stop_before_the_warm_up_is_said_and_recorded(tmp_path, tiny_parts, capsys):
    out = tmp_path / "m.pt"  # --minutes ends the run after its first step
    assert T.main(ARGV + ["--out", str(out), "--steps", "100", "--minutes", "1e-9"]) == 0
    err = capsys.readouterr().err
    assert err == ("warning: stopped by --minutes 1e-09 at step 1 of 100, before the warm-up "
                   "ended at step 30 (--steps x 0.3): it trained without the reprojection loss "
                   "(lambda2); give fewer --steps or more --minutes\n")
    meta = load_checkpoint(out)[3]
    assert (meta["stopped_by"], meta["steps"], meta["warmup_step"],
            meta["warmup_cut_short"]) == ("minutes", 1, 30, True)
    assert T.main(ARGV + ["--out", str(out), "--overwrite"]) == 0  # stopped by --steps
    assert capsys.readouterr().err == ""
    meta = load_checkpoint(out)[3]
    assert (meta["stopped_by"], meta["warmup_cut_short"]) == ("steps", False)
    # nothing switches on at the warm-up's end of such a run: no warning
    assert T.main(ARGV + ["--out", str(out), "--overwrite", "--steps", "100", "--minutes",
                          "1e-9", "--no-reproj-loss"]) == 0
    assert capsys.readouterr().err == ""


def test_warmup_step_is_the_first_step_of_lambda2():
    from hybrid_vb.model.losses import Criterion

    for n in (1, 3, 7, 10, 6000, 6001):
        cfg = TrainConfig(max_steps=n)
        w = T.warmup_step(cfg)
        crit = Criterion(cfg)
        assert crit.weights(w / n)["proj"] > 0
        assert w == 1 or crit.weights((w - 1) / n)["proj"] == 0


def test_an_unwritable_loss_log_is_one_line(tmp_path, tiny_parts, capsys):
    if not Path("/dev/full").exists():
        pytest.skip("needs /dev/full")
    out = tmp_path / "m.pt"
    assert T.main(ARGV + ["--out", str(out), "--loss-log", "/dev/full", "--overwrite"]) == 2
    assert capsys.readouterr().err == ("error: --loss-log /dev/full: cannot be written (No "
                                       "space left on device); no checkpoint was written\n")
    assert not out.exists()


def test_a_checkpoint_that_cannot_be_written_is_one_line(tmp_path):
    # a file-size limit fails the real write as a full disk does; it was a RuntimeError
    # traceback from torch's inline_container
    out = tmp_path / "m.pt"
    r = run_capped("hybrid_vb.train", [*ARGV, "--out", out, "--max-sequences", "1"])
    assert r.returncode == 2, r.stderr
    assert r.stderr == (f"error: --out {out}: cannot be written (File too large); no "
                        "checkpoint was written\n")
    assert list(tmp_path.iterdir()) == []


def test_refused_runs_make_no_folder_and_ask_for_the_right_fix(tmp_path, capsys, no_render):
    # the suffix was checked after --out's folders were made
    out = tmp_path / "nofolder" / "sub" / "o.txt"
    assert T.main(ARGV + ["--out", str(out)]) == 2
    assert capsys.readouterr().err.startswith(f"error: --out {out}: a checkpoint's name ends")
    assert not (tmp_path / "nofolder").exists()
    # --out over --init asked for --overwrite, which check_distinct then refused
    init = tmp_path / "init.pt"
    init.write_text("x")
    assert T.main(ARGV + ["--out", str(init), "--init", str(init)]) == 2
    assert capsys.readouterr().err == (f"error: --out: {init} is also --init, which it would "
                                       "overwrite; give another path\n")
