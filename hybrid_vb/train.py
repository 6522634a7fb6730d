"""``python -m hybrid_vb.train``: train one ViewBirdiformer (or TransMotion) model.

Teacher forcing with the ground-truth t - 1 state makes every frame an independent sample, so
training is batched over frames. Rollout robustness comes from perturbing that state and, with
``--rollout-mix`` (off by default) after the warm-up, from scheduled sampling: a share of the
batches takes its t - 1 state from the model's own rollout of the training sequences
(regenerated every 500 steps, ``TrainConfig.rollout_refresh``); ``--bptt`` trains on windows
of the model's own rollout (how the shipped ``vb_r_all_noisy.pt`` was made, README "Train your
own").
The checkpoint kept is the one with the best validation score (one-step and rollout errors on
the val part); it stores the weights and the whole config (``torch.load(weights_only=True)``)
and, in its meta, the run so far (steps, minutes, the sequences; at the end ``stopped_by``:
steps or minutes). A run none of whose validation scores is finite (a diverged model) writes
no checkpoint and exits 3. The reprojection loss (lambda2) and ``--rollout-mix`` switch on
after a warm-up counted in steps (the first 0.3 of ``--steps``): a run that ``--minutes``
stops before then never trained with them, which it warns about at the end.

Several processes (DistributedDataParallel: gloo on the CPU, nccl with ``--device cuda``)::

    OMP_NUM_THREADS=1 torchrun --standalone --nproc_per_node 4 -m hybrid_vb.train <options>

(``python -m torch.distributed.run`` is the same launcher; same options, ``--batch`` stays
the global batch, ``--threads`` is per process.)

Every rank draws the same global batch (same seed) and trains on its share of the frames
(``frames[rank::world]``, perturbed exactly as one process would perturb them); each loss term
is weighted by the rank's share of the global count it is normalised by, so the gradients
DDP averages are those of the global batch, up to float rounding. Rank 0 alone validates,
writes the checkpoint (same keys as a single-process one) and prints; loop exits and
branches follow rank 0. The single-process command runs no collective and is unchanged.
The global batch must be a multiple of the number of processes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time
from pathlib import Path

import numpy as np
import torch

from . import distributed
from .cli_text import ArgumentParser, plain
from .data.eth_ucy import TRAIN_SCENES
from .data.render import CONDITIONS
from .errors import HybridVBError
from .model.bptt import RolloutWindows, window_loss
from .model.checkpoint import build_model, save_checkpoint
from .model.config import ModelConfig, TrainConfig
from .model.dataset import FrameDataset, perturb_inputs, select_rows
from .model.losses import Criterion
from .npzio import check_distinct, check_writable, missing_part, remove_if_empty
from .parallel import held_interrupt
from .train_data import every_kth, part_sequences, refresh_rollout_states
from .train_data import part_cameras as part_cameras  # re-exported: tests and scripts
from .train_data import split_sequences as split_sequences
from .train_steps import (
    _global_terms,
    _to_device,
    check_init,
    initial_weights,
    shard_masked_mean,
    update_ema,
    validation_metrics,
)


class NonFiniteLoss(HybridVBError):
    pass


class NoFiniteScore(NonFiniteLoss):
    """No validation reached a finite score: nothing was written (an old ``--out`` is left as
    it was)."""


def warmup_step(cfg: TrainConfig) -> int:
    """The first step whose ``step / max_steps`` reaches ``proj_warmup``: where the
    reprojection loss (lambda2) and the rollout mix switch on (:class:`Criterion`)."""
    w = max(1, math.ceil(cfg.proj_warmup * cfg.max_steps))
    while w > 1 and (w - 1) / cfg.max_steps >= cfg.proj_warmup:  # float rounding of the ceil
        w -= 1
    while w <= cfg.max_steps and w / cfg.max_steps < cfg.proj_warmup:
        w += 1
    return w


def warmup_cut_short(cfg: TrainConfig, step: int, stopped_by: str) -> str | None:
    """The warning for a run that ``--minutes`` stopped at ``step`` before the warm-up ended
    (so it never trained with what switches on there); None for any other run."""
    uses = [what for what, on in (("the reprojection loss (lambda2)", cfg.reproj_loss and
                                   cfg.model.kind == "viewbirdiformer"),
                                  ("the rollout mix", cfg.rollout_mix > 0 and
                                   cfg.model.kind == "viewbirdiformer")) if on]
    w = warmup_step(cfg)
    if stopped_by != "minutes" or step >= w or not uses:
        return None
    return (f"stopped by --minutes {cfg.max_minutes:g} at step {step} of {cfg.max_steps}, "
            f"before the warm-up ended at step {w} (--steps x {cfg.proj_warmup:g}): it "
            f"trained without {' and '.join(uses)}; give fewer --steps or more --minutes")


def _kept(out: Path, best: dict) -> str:
    """What a run that fails now leaves at ``out``: the checkpoint it wrote, or nothing."""
    if best.get("step") is not None:
        return f"the best checkpoint so far is kept: {out} (step {best['step']})"
    return "no checkpoint was written"


def _open_loss_log(path: Path):
    """``(file, temporary)``: an existing regular ``path`` (an --overwrite run) is replaced
    only once the run writes its first checkpoint: until then the lines go to a temporary
    file beside it (``temporary``; else None), so a run that ends before leaves the old log
    as it was."""
    import tempfile

    try:
        if path.is_file():
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            return os.fdopen(fd, "w"), Path(tmp)
        return open(path, "w"), None
    except OSError as exc:
        raise HybridVBError(f"--loss-log {path}: cannot be written "
                            f"({exc.strerror or type(exc).__name__})") from None


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`train`'s steps: ``best_step`` is the step of the checkpoint
    written to ``out`` so far (None: none written yet, or a rank other than 0)."""

    def __init__(self, best_step: int | None):
        super().__init__()
        self.best_step = best_step


def train(cfg: TrainConfig, out: Path, quiet: bool = False, train_seqs=None, val_seqs=None,
          log=print, loss_log: Path | None = None, device: str = "cpu") -> dict:
    """Train one model; write the best checkpoint to ``out``. Returns a summary dict.

    Under ``torchrun`` (process group initialised, see :mod:`hybrid_vb.distributed`) the model
    is wrapped in DDP and each rank trains on its share of every global batch; only rank 0
    validates, writes ``out`` / ``loss_log`` and logs. ``loss_log``: a JSON line per step
    ``{"step", <loss term>: global value}``. ``device``: where the model trains ("cpu", or
    "cuda": each rank on GPU ``LOCAL_RANK``); validation, the scheduled-sampling rollouts and
    the checkpoint use a CPU copy of the weights, as the estimator does."""
    import copy

    from tqdm import tqdm

    rank, world = distributed.rank(), distributed.world_size()
    main_rank = rank == 0
    quiet = quiet or not main_rank
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    t_start = time.time()
    if not 0.0 <= cfg.ema < 1.0:  # the config's own checks: before the data is rendered
        raise HybridVBError(f"--ema must lie in [0, 1), got {cfg.ema:g}")
    use_bptt = cfg.bptt_frames > 0
    if use_bptt and (world > 1 or device != "cpu"):
        raise HybridVBError("--bptt trains in one CPU process (no torchrun, no --device cuda)")
    if use_bptt and cfg.model.kind == "transmotion":
        raise HybridVBError("--bptt needs a model that predicts the camera (viewbirdiformer)")
    subset = train_seqs is not None  # sequences given (--max-sequences): a subset, said below
    if train_seqs is None:
        if not quiet:  # a minute of rendering before the first step: say what is happening
            log(f"rendering {cfg.scene}/{cfg.split}/{cfg.condition} (train and val parts) from "
                "the bundled trajectories ...")
        train_seqs, val_seqs = part_sequences(cfg, "train"), part_sequences(cfg, "val")
    ds = FrameDataset(train_seqs, cfg.model.keep_frames, cfg.smooth_states)
    if not quiet:
        log(f"training on {len(train_seqs)} sequences ({len(ds)} frames), validating on "
            f"{len(val_seqs)} every {cfg.eval_every} steps; until step {cfg.max_steps} or "
            f"{cfg.max_minutes:g} min")
    if len(ds) == 0:
        raise HybridVBError("no training frames")
    n_batch = min(cfg.batch_frames, len(ds))
    if n_batch % world:
        raise HybridVBError(f"the global batch ({n_batch} frames) must be a multiple of the "
                            f"number of processes ({world})")
    dev = torch.device(device)
    if dev.type == "cuda":
        dev = torch.device("cuda", distributed.local_rank())
        torch.cuda.set_device(dev)
    net = build_model(cfg.model)  # the bare model: validation, rollouts, checkpoints
    initial_weights(net, cfg)
    net = net.to(dev)
    net.train()
    windows = None
    ema = copy.deepcopy(net).eval() if cfg.ema > 0 else None

    def on_cpu(m=None):  # the weights as the CPU code paths (rollouts, checkpoints) need them
        m = net if m is None else m
        return m if dev.type == "cpu" else copy.deepcopy(m).cpu()

    model = distributed.wrap_model(net)  # DDP under torchrun, else net itself
    crit = Criterion(cfg, masked_mean=shard_masked_mean(world))
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    log_file, log_tmp = _open_loss_log(loss_log) if (loss_log and main_rank) else (None, None)
    # what an --overwrite run leaves as it was while it has written no checkpoint
    old_files = [p for p in (out, log_tmp and loss_log) if p and Path(p).is_file()]
    best = {"score": math.inf}
    best_net = None  # a copy of the weights written to out: the final rewrite's, none other
    history = []
    deadline = t_start + 60.0 * cfg.max_minutes
    bar = tqdm(total=cfg.max_steps, desc=f"train {cfg.model.kind} {cfg.scene}/{cfg.split}/"
               f"{cfg.condition}", disable=quiet or None, file=sys.stderr, unit="step")
    use_rollout_mix = cfg.rollout_mix > 0 and getattr(net, "predicts_camera", True)
    step = 0

    def meta_now(vm, step, stopped_by=None):  # every write holds the run's record so far
        return {"val": vm, "step": vm["step"], "train_minutes": (time.time() - t_start) / 60.0,
                "steps": step, "stopped_by": stopped_by, "warmup_step": warmup_step(cfg),
                "train_frames": len(ds), "train_sequences": len(train_seqs), "subset": subset}

    def write_log(line):
        try:
            log_file.write(line)
            log_file.flush()
        except OSError as exc:  # a full disk: the checkpoint written so far is kept
            why = exc.strerror or type(exc).__name__
            raise HybridVBError(f"--loss-log {loss_log}: cannot be written ({why}); "
                                f"{_kept(out, best)}") from None

    def write_checkpoint(net_cpu, meta):
        try:
            save_checkpoint(out, net_cpu, cfg, meta=meta)
        except OSError as exc:  # atomic: the file written before is still whole
            why = exc.strerror or type(exc).__name__
            raise HybridVBError(f"--out {out}: cannot be written ({why}); "
                                f"{_kept(out, best)}") from None

    try:
        for step in range(1, cfg.max_steps + 1):
            frac = step / cfg.max_steps
            # every rank refreshes its own copy (identical weights); agree() makes the branches
            # and the loop exit rank 0's on all ranks
            if use_rollout_mix and frac >= cfg.proj_warmup and distributed.agree(
                    ds.rollout is None or step % cfg.rollout_refresh == 0):
                refresh_rollout_states(on_cpu(), ds, cfg.smooth_states)
            frames = rng.choice(len(ds), size=n_batch, replace=False)
            from_rollout = distributed.agree(
                ds.rollout is not None and rng.random() < cfg.rollout_mix)
            batch = ds.batch(frames, use_rollout=from_rollout)
            if not from_rollout:
                batch["inputs"] = perturb_inputs(batch["inputs"], cfg, gen)
            if world > 1:  # the global batch, perturbed as by one process; this rank's share
                batch = select_rows(batch, slice(rank, None, world))
            if dev.type != "cpu":
                batch = _to_device(batch, dev)
            losses = crit(model(batch["inputs"]), batch, frac)
            if use_bptt:  # windows rolled on the model's own states, with gradients
                if windows is None or (step - 1) % cfg.bptt_refresh == 0:
                    pick = rng.choice(len(train_seqs), size=min(cfg.bptt_sequences,
                                                                 len(train_seqs)), replace=False)
                    windows = RolloutWindows([train_seqs[i] for i in pick], cfg.bptt_frames)
                    windows.refresh(net)
                if len(windows):
                    wl = window_loss(net, *windows.sample(rng, cfg.bptt_batch), cfg.ego_yaw_weight)
                    losses["bptt_cam"], losses["bptt_ped"] = wl["cam"], wl["ped"]
                    losses["total"] = losses["total"] + cfg.bptt_weight * (
                        wl["cam"] + cfg.bptt_ped_weight * wl["ped"])
            terms = _global_terms(losses)  # the same on every rank
            if not math.isfinite(terms["total"]):
                bad = {k: round(v, 4) for k, v in terms.items()}
                raise NonFiniteLoss(f"non-finite loss at step {step}: {bad}; stopping (lower --lr "
                                    "or check the data)")
            opt.zero_grad(set_to_none=True)
            losses["total"].backward()  # DDP: averages the gradients over the ranks
            torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
            opt.step()
            if ema is not None:
                update_ema(ema, net, cfg.ema)
            bar.update(1)
            if log_file is not None:
                write_log(json.dumps({"step": step, **terms}) + "\n")
            if step % 10 == 0:
                bar.set_postfix({k: f"{v:.3f}" for k, v in terms.items()})
            last = distributed.agree(step == cfg.max_steps or time.time() > deadline)
            if main_rank and (step % cfg.eval_every == 0 or last):
                cpu_net = on_cpu(ema)  # with --ema the averaged weights are validated and saved
                try:
                    vm = validation_metrics(cpu_net, val_seqs, cfg.smooth_states, cfg.select)
                except torch.linalg.LinAlgError:  # a diverged model's rollout: no score
                    vm = {"score": math.nan, "failed": "LinAlgError (a singular solve)"}
                    cpu_net.train()
                vm["step"] = step
                history.append(vm)
                if math.isfinite(vm["score"]) and vm["score"] < best["score"]:
                    # Ctrl-C held: the file written and what the run says it kept agree
                    with held_interrupt():
                        write_checkpoint(cpu_net, meta_now(vm, step))
                        best, best_net = dict(vm), copy.deepcopy(cpu_net)  # what was written
                        if log_tmp is not None:  # the run has a checkpoint: its log replaces
                            os.replace(log_tmp, loss_log)  # the old one
                            log_tmp = None
                if not quiet:
                    bar.write(" ".join(f"{k}={v:.4f}" if isinstance(v, float) else f"{k}={v}"
                                       for k, v in vm.items()))
            if last:
                break
    except KeyboardInterrupt:  # what was written so far, for the CLI's last line
        raise Interrupted(best.get("step") if main_rank else None) from None
    finally:
        bar.close()
        if log_file is not None:
            try:
                log_file.close()
            except OSError:
                pass
        if log_tmp is not None:  # no checkpoint written: the old --loss-log stays
            log_tmp.unlink(missing_ok=True)
    minutes = (time.time() - t_start) / 60.0
    stopped_by = "steps" if step == cfg.max_steps else "minutes"
    summary = {"best": best, "steps": step, "minutes": minutes, "history": history,
               "train_frames": len(ds), "val_sequences": len(val_seqs), "stopped_by": stopped_by}
    if not main_rank:  # rank 0 rewrites the meta alone; the others wait for it to finish
        distributed.barrier()
        return summary
    if best_net is None:  # every validation's score was NaN or infinite: nothing written
        distributed.barrier()
        last = history[-1]["score"] if history else float("nan")
        kept = " and ".join(map(str, old_files))
        raise NoFiniteScore(f"no validation score was finite ({len(history)} validation"
                            f"{'s' if len(history) != 1 else ''}, the last at step {step}: "
                            f"score {last:g}); no checkpoint written"
                            + (f" (the existing {kept} left as "
                               f"{'it was' if len(old_files) == 1 else 'they were'})"
                               if old_files else "") + "; lower --lr or check the data")
    note = warmup_cut_short(cfg, step, stopped_by)
    try:  # the run's totals in the meta of the checkpoint it wrote (atomic: Ctrl-C keeps it)
        write_checkpoint(best_net, {**meta_now(best, step, stopped_by), "train_minutes": minutes,
                                    "warmup_cut_short": note is not None})
    except KeyboardInterrupt:
        raise Interrupted(best.get("step")) from None
    took = f"{minutes:.1f} min" if minutes >= 1 else f"{60 * minutes:.0f} s"
    log(f"trained {cfg.model.kind} on {cfg.scene}/{cfg.split}/{cfg.condition}: {step} steps in "
        f"{took}; best val step {best.get('step')} score {best['score']:.4f} "
        f"-> {out}" + (f" ({world} processes)" if world > 1 else ""))
    if note is not None:
        print(f"warning: {note}", file=sys.stderr)
    distributed.barrier()
    return summary


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="python -m hybrid_vb.train", description=plain(__doc__),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", required=True, choices=TRAIN_SCENES + ("all",),
                   help="intra: the scene trained on (all: the union of the three); cross: the "
                   "test scene (train on the other two)")
    p.add_argument("--split", required=True, choices=("intra", "cross"),
                   help="intra: the scene's own train part; cross: the other training scenes "
                   "(the paper's -I / -C)")
    p.add_argument("--condition", default="noisy", choices=CONDITIONS,
                   help="boxes to train on: ideal (exact), noisy (1 px std per box edge, 5 %% "
                   "missed, true heights N(1.7, 0.07) m) or tracked (noisy boxes and "
                   "phantoms linked by a SORT tracker; "
                   "default: noisy)")
    p.add_argument("--model", default="viewbirdiformer", choices=("viewbirdiformer",
                                                                  "transmotion"),
                   help="viewbirdiformer (camera and pedestrians; what smooth refines) or "
                   "transmotion (the paper's on-ground motion baseline, no camera; default: "
                   "viewbirdiformer)")
    p.add_argument("--out", required=True, type=Path,
                   help="checkpoint file to write (.pt or .pth); refused if it exists, unless "
                   "--overwrite")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out (and --loss-log) instead of refusing: both "
                   "are replaced at the run's first checkpoint (the first validation with a "
                   "finite score; until then they are left as they were), so a run started by "
                   "mistake replaces a trained (and calibrated) model minutes in")
    p.add_argument("--seed", type=int, default=0, help="weights and batches (default: 0)")
    p.add_argument("--minutes", type=float, default=10.0,
                   help="wall-clock budget; training stops at --minutes or --steps, whichever "
                   "comes first. The warm-up is counted in steps (the first 0.3 of --steps, "
                   "without the reprojection loss and --rollout-mix): a run --minutes stops "
                   "before it ends never trains with them; it warns so, and the checkpoint's "
                   "meta says stopped_by and steps (give fewer --steps or more --minutes; "
                   "default: 10)")
    p.add_argument("--steps", type=int, default=6000, help="optimiser steps (default: 6000)")
    p.add_argument("--batch", type=int, default=128, help="frames per batch (default: 128)")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam's learning rate (default: 1e-3)")
    p.add_argument("--eval-every", type=int, default=500,
                   help="steps between validations (one-step and rollout dx on the val part, "
                   "os_dx / ro_dx in the log; the best checkpoint is kept; default: 500)")
    p.add_argument("--no-rel-transform", action="store_true",
                   help="ablation: decoder queries in world coordinates")
    p.add_argument("--no-reproj-loss", action="store_true", help="ablation: lambda2 = 0")
    p.add_argument("--no-ego-hint", action="store_true",
                   help="no least-squares ego-motion input / base")
    p.add_argument("--no-residual", action="store_true",
                   help="heads predict absolute values (no geometric bases)")
    p.add_argument("--rollout-mix", type=float, default=0.0,
                   help="share of batches (0 to 1) whose t-1 state is the model's own rollout, "
                   "after the warm-up (viewbirdiformer only; default: 0, off)")
    p.add_argument("--smooth-states", action="store_true", help="Kalman-smoothed box centres")
    p.add_argument("--init", default="", metavar="CKPT",
                   help="start from this checkpoint's weights (same model flags)")
    p.add_argument("--bptt", type=int, default=0, metavar="K",
                   help="also train on the model's own rollouts: windows of K frames started "
                   "from its rollout state, rolled with gradients, scored on the camera's and "
                   "the pedestrians' motion since the window start (0: off)")
    p.add_argument("--bptt-batch", type=int, default=16,
                   help="--bptt windows per step (default: 16)")
    p.add_argument("--bptt-weight", type=float, default=1.0,
                   help="weight of the --bptt window loss beside the per-frame loss "
                   "(default: 1)")
    p.add_argument("--bptt-ped-weight", type=float, default=1.0,
                   help="weight of the window loss's pedestrian term relative to the camera's "
                   "(default: 1)")
    p.add_argument("--bptt-refresh", type=int, default=100,
                   help="steps between re-rolling the sequences the --bptt windows start "
                   "from (default: 100)")
    p.add_argument("--cameras", type=int, default=0, metavar="K",
                   help="render train and val with K random cameras (0: the default camera)")
    p.add_argument("--camera-seed", type=int, default=1000,
                   help="the draw of --cameras (train: this seed, val: the next; default: "
                   "1000)")
    p.add_argument("--select", choices=("score", "rollout"), default="score",
                   help="checkpoint choice on val: score (os_dx + 5 os_dr + os_dt + 0.1 (ro_dx + "
                   "ro_dt): one-step dx, dr, dt and a tenth of the rollout's dx + dt) or "
                   "rollout (ro_dx + ro_dt; viewbirdiformer only: TransMotion is chosen on "
                   "os_dx); default: score")
    p.add_argument("--ema", type=float, default=0.0, metavar="DECAY",
                   help="validate and save an exponential moving average of the weights "
                   "(decay per step, e.g. 0.995; 0: off)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads per process (default: 1)")
    p.add_argument("--max-sequences", type=int, default=None, metavar="K",
                   help="use at most K of the train and K of the val sequences, evenly spaced "
                   "(every k-th; quick runs and tests)")
    p.add_argument("--loss-log", type=Path, default=None, metavar="FILE",
                   help="write one JSON line per step: step and the global loss terms "
                   "(rank 0 under torchrun); an existing one (--overwrite) is replaced at "
                   "the run's first checkpoint")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu",
                   help="where the model trains (cuda: one GPU per process, LOCAL_RANK under "
                   "torchrun, nccl); validation and checkpoints always on the CPU")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def config_from_args(a) -> TrainConfig:
    mcfg = ModelConfig(kind=a.model, rel_transform=not a.no_rel_transform,
                       ego_hint=not (a.no_ego_hint or a.no_rel_transform),
                       residual_heads=not a.no_residual)
    return TrainConfig(scene=a.scene, split=a.split, condition=a.condition, seed=a.seed,
                       lr=a.lr, batch_frames=a.batch, max_minutes=a.minutes, max_steps=a.steps,
                       eval_every=a.eval_every, reproj_loss=not a.no_reproj_loss,
                       rollout_mix=a.rollout_mix, smooth_states=a.smooth_states,
                       threads=a.threads, bptt_frames=a.bptt, bptt_batch=a.bptt_batch,
                       bptt_weight=a.bptt_weight, bptt_ped_weight=a.bptt_ped_weight,
                       bptt_refresh=a.bptt_refresh,
                       cameras=a.cameras, camera_seed=a.camera_seed, select=a.select,
                       init=a.init, ema=a.ema, model=mcfg)


def check_arguments(a) -> None:
    """Refuse a bad option value in one line naming the option and the value (a
    :class:`HybridVBError`), before anything is rendered or trained."""
    def refuse(flag, value, what):
        raise HybridVBError(f"{flag} must be {what}, got {value:g}" if isinstance(value, float)
                            else f"{flag} must be {what}, got {value}")

    for flag, value in (("--steps", a.steps), ("--batch", a.batch),
                        ("--eval-every", a.eval_every), ("--bptt-batch", a.bptt_batch),
                        ("--bptt-refresh", a.bptt_refresh), ("--threads", a.threads)):
        if value <= 0:
            refuse(flag, value, "a positive integer")
    for flag, value in (("--bptt", a.bptt), ("--cameras", a.cameras),
                        ("--camera-seed", a.camera_seed)):
        if value < 0:
            refuse(flag, value, ">= 0")
    if not 0 <= a.seed < 2 ** 64:  # torch's and numpy's seeds
        refuse("--seed", a.seed, "in [0, 2^64)")
    if a.max_sequences is not None and a.max_sequences <= 0:
        refuse("--max-sequences", a.max_sequences, "positive (leave it out for all)")
    if not (math.isfinite(a.lr) and a.lr > 0):
        refuse("--lr", a.lr, "a positive finite number")
    if not a.minutes > 0:  # inf: no time limit
        refuse("--minutes", a.minutes, "positive")
    if not 0.0 <= a.rollout_mix <= 1.0:
        refuse("--rollout-mix", a.rollout_mix, "a share in [0, 1]")
    if not 0.0 <= a.ema < 1.0:
        refuse("--ema", a.ema, "in [0, 1) (0: off)")
    for flag, value in (("--bptt-weight", a.bptt_weight),
                        ("--bptt-ped-weight", a.bptt_ped_weight)):
        if not (math.isfinite(value) and value >= 0):
            refuse(flag, value, "a finite number >= 0")
    if a.scene == "all" and a.split != "intra":
        raise HybridVBError("--scene all needs --split intra")
    if a.bptt and a.model != "viewbirdiformer":
        raise HybridVBError("--bptt needs a model that predicts the camera (viewbirdiformer)")
    if a.bptt and a.device != "cpu":
        raise HybridVBError("--bptt trains in one CPU process (no torchrun, no --device cuda)")
    if a.model == "transmotion":  # it estimates no camera: no rollout to score or to mix in
        if a.select == "rollout":
            raise HybridVBError("--select rollout needs a model that rolls out the camera "
                                "(viewbirdiformer); TransMotion is chosen on one-step dx")
        if a.rollout_mix > 0:
            raise HybridVBError("--rollout-mix needs a model that rolls out the camera "
                                "(viewbirdiformer); TransMotion trains on the true states")


def interrupted_line(out: Path, exc: BaseException, existed, rank: int = 0) -> str:
    """The last line of a run stopped by Ctrl-C: the checkpoint kept (its file and step), or
    that none was written yet (an --overwrite run's old --out and --loss-log, ``existed``,
    left as they were: train replaces them at its first checkpoint)."""
    step = getattr(exc, "best_step", None)
    if rank != 0:
        return "interrupted (rank 0 writes the checkpoint)"
    if step is not None:
        return f"interrupted; the best checkpoint so far is kept: {out} (step {step})"
    existed = [str(p) for p in existed]
    return ("interrupted; no checkpoint was written yet"
            + (f" (the existing {' and '.join(existed)} "
               f"{'is' if len(existed) == 1 else 'are'} left as "
               f"{'it was' if len(existed) == 1 else 'they were'})" if existed else ""))


def _collective_failure(exc: BaseException, world: int) -> str | None:
    """One line for an error of a collective (a peer died, a timeout) under torchrun; None for
    any other error. gloo reports them as RuntimeError("[.../gloo/...] message")."""
    if world == 1 or not isinstance(exc, (torch.distributed.DistError, RuntimeError)):
        return None
    text = str(exc).strip()
    if not isinstance(exc, torch.distributed.DistError) and "gloo" not in text:
        return None
    line = re.sub(r"^\[[^\]]*\]\s*", "", text.splitlines()[0] if text else type(exc).__name__)
    return line.split(". ")[0]


def main(argv=None) -> int:
    from .errors import quiet_pipe

    quiet_pipe(argv)
    a = build_parser().parse_args(argv)
    where, rank, world = "", 0, 1  # where: "[rank r/W] " in front of errors under torchrun
    # an --overwrite run's old --out and --loss-log: kept until it writes its first checkpoint
    existed = [p for p in (a.out, a.loss_log) if p is not None and p.is_file()]
    outputs = [(flag, Path(v)) for flag, v in (("--out", a.out), ("--loss-log", a.loss_log))
               if v is not None]
    made = []  # the folders of the outputs this run creates: removed again if left empty
    rc = 0
    try:
        check_arguments(a)  # every option's value, before any data is rendered
        # what needs no file first: a refused run makes no folder
        for flag, value in outputs:
            if value.is_dir():
                raise HybridVBError(f"{flag} {value}: is a folder; give a file name")
        if a.out.suffix.lower() not in (".pt", ".pth"):  # a typo'd --out npz / jsonl
            raise HybridVBError(f"--out {a.out}: a checkpoint's name ends in .pt (or .pth); "
                                f"e.g. --out {a.out.with_suffix('.pt')}")
        check_distinct(outputs, [("--init", a.init or None)])  # before --overwrite is asked for
        if a.device == "cuda" and not torch.cuda.is_available():
            raise HybridVBError("--device cuda: this torch build sees no CUDA device")
        if a.init:  # a missing or unreadable file, or another model, before the data is made
            check_init(config_from_args(a))
        for flag, value in outputs:  # checked before the training, not after it
            if value.exists() and not a.overwrite:
                raise HybridVBError(f"{flag} {value}: exists (an earlier run's?); pass "
                                    "--overwrite to replace it, or give another path")
        for flag, value in outputs:
            made.append((value.parent, missing_part(value.parent)))
            check_writable(value.parent, f"{flag} {value}")
        rank, world = distributed.init_from_env(a.device)
        where = f"[rank {rank}/{world}] " if world > 1 else ""
        cfg = config_from_args(a)
        train_seqs = val_seqs = None
        if a.max_sequences:
            if not a.quiet and rank == 0:
                print(f"rendering {cfg.scene}/{cfg.split}/{cfg.condition} (train and val "
                      "parts) from the bundled trajectories ...")
            train_seqs, val_seqs = (
                every_kth(part_sequences(cfg, part), a.max_sequences)
                for part in ("train", "val"))
        train(cfg, a.out, quiet=a.quiet, train_seqs=train_seqs, val_seqs=val_seqs,
              loss_log=a.loss_log, device=a.device)
    except NonFiniteLoss as exc:
        print(f"{where}error: {exc}", file=sys.stderr)
        rc = 3
    except HybridVBError as exc:
        print(f"{where}error: {exc}", file=sys.stderr)
        rc = 2
    except OSError as exc:  # a write train() does not name itself
        print(f"{where}error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        rc = 2
    except (torch.distributed.DistError, RuntimeError) as exc:
        msg = _collective_failure(exc, world)
        if msg is None:
            raise
        print(f"{where}error: distributed training failed (another rank failed or timed out): "
              f"{msg}", file=sys.stderr)
        rc = 4
    except KeyboardInterrupt as exc:
        print(f"{where}{interrupted_line(a.out, exc, existed, rank)}", file=sys.stderr)
        rc = 130
    finally:
        distributed.cleanup()
    if rc != 0:
        for folder, top in made:
            remove_if_empty(folder, top)
    return rc


if __name__ == "__main__":
    sys.exit(main())
