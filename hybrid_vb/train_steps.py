"""The pieces of one training step and its bookkeeping (:mod:`hybrid_vb.train`): the initial
weights, the validation score, the weight average (EMA), and the loss terms of a global batch
split over DistributedDataParallel ranks."""

from __future__ import annotations

import torch

from . import distributed
from .errors import HybridVBError
from .metrics import error_terms, summarize
from .model.checkpoint import load_checkpoint
from .model.config import TrainConfig
from .model.dataset import map_batch
from .model.rollout import one_step, rollout_sequences


def check_init(cfg: TrainConfig):
    """``cfg.init``'s network, checked against the model ``cfg`` asks for (one network, the
    same architecture; else a one-line error); None without ``--init``. Needs no model built:
    the CLI calls it before the data is rendered."""
    if not cfg.init:
        return None
    src, src_cfg, _, _ = load_checkpoint(cfg.init, plain=True, name="--init")
    from .model.ensemble import Ensemble

    if isinstance(src, Ensemble):
        raise HybridVBError(f"--init {cfg.init}: an ensemble of networks; start from one "
                            "network's checkpoint")
    a, b = src_cfg.model.architecture(), cfg.model.architecture()
    if a != b:
        diff = {k: v for k, v in a.items() if b[k] != v}
        raise HybridVBError(f"--init {cfg.init}: its model differs from the one asked for "
                            f"({diff}); pass the same --model / ablation flags")
    return src


def initial_weights(net, cfg: TrainConfig) -> None:
    """Load ``cfg.init``'s weights into ``net`` (same architecture, or a one-line error)."""
    src = check_init(cfg)
    if src is not None:
        net.load_state_dict(src.state_dict())


def validation_metrics(model, val_seqs, smooth_states: bool, select: str = "score") -> dict:
    model.eval()
    with torch.inference_mode():
        os_res = one_step(model, val_seqs, smooth_states)
        ro_res = rollout_sequences(model, val_seqs, smooth_states) \
            if getattr(model, "predicts_camera", True) else None
    m = summarize([error_terms(s, r["camera"], r["positions"], "one-step")
                   for s, r in zip(val_seqs, os_res)])
    out = {"os_dx": m["dx"], "os_dt": m["dt"], "os_dr": m["dr"]}
    if ro_res is not None:
        r = summarize([error_terms(s, e["camera"], e["positions"], "rollout")
                       for s, e in zip(val_seqs, ro_res)])
        out.update(ro_dx=r["dx"], ro_dt=r["dt"], ro_dr=r["dr"])
        out["score"] = (r["dx"] + r["dt"] if select == "rollout" else
                        out["os_dx"] + 5 * out["os_dr"] + out["os_dt"] + 0.1 * (r["dx"] + r["dt"]))
    else:
        out["score"] = out["os_dx"]
    model.train()
    return out


@torch.no_grad()
def update_ema(ema: torch.nn.Module, net: torch.nn.Module, decay: float) -> None:
    """``ema <- decay * ema + (1 - decay) * net``, parameter by parameter (buffers copied)."""
    for pe, p in zip(ema.parameters(), net.parameters()):
        pe.mul_(decay).add_(p.detach().to(pe.device), alpha=1.0 - decay)
    for be, b in zip(ema.buffers(), net.buffers()):
        be.copy_(b.to(be.device))


def shard_masked_mean(world: int):
    """Under DDP, the masked mean :class:`Criterion` takes: one rank's share of the global
    batch's mean, ``world * sum_rank / count_global`` (the counts all-reduced), so that DDP's
    average of the rank gradients is the gradient of the single-process loss of the global
    batch. The per-frame ``.mean()`` terms need no correction: the shards are equally large.
    None for one process (the plain mean)."""
    if world == 1:
        return None

    def share_of_global_mean(x, mask):
        m = mask.to(x.dtype)
        n_global = distributed.all_reduce_sum(m.sum().detach())
        return world * (x * m).sum() / n_global.clamp(min=1.0)

    return share_of_global_mean


def _global_terms(losses: dict) -> dict[str, float]:
    """The loss terms averaged over the ranks (= the global batch's terms), as floats."""
    names = list(losses)
    vals = distributed.all_reduce_mean(torch.stack([losses[k].detach() for k in names]))
    return {k: float(v) for k, v in zip(names, vals)}


def _to_device(batch: dict, dev: torch.device) -> dict:
    """Every tensor of a :meth:`FrameDataset.batch` (the inputs' too) on ``dev``."""
    return map_batch(batch, lambda v: v.to(dev) if torch.is_tensor(v) else v)

