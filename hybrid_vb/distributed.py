"""Process-group helpers for data-parallel training under ``torchrun`` (``hybrid_vb.train``).

A run is distributed when the launcher set ``WORLD_SIZE`` > 1 (with ``RANK``, ``LOCAL_RANK``,
``MASTER_ADDR`` and ``MASTER_PORT``, as ``torchrun`` / ``python -m torch.distributed.run`` do).
Otherwise every helper is a no-op that returns what one process would have: ``rank() == 0``,
``world_size() == 1``, ``agree(flag) is flag``, reductions return their input unchanged. So
the single-process code path runs no collective at all.

Backend: gloo for CPU tensors (the trainer's device), nccl only for a CUDA device.
"""

from __future__ import annotations

import os
from datetime import timedelta

import torch

from .errors import HybridVBError

#: Any collective (and the rendezvous) that waits longer than this fails instead of hanging;
#: it must exceed the longest stretch one rank works alone (rank 0's validation + checkpoint).
TIMEOUT = timedelta(minutes=5)


class DistributedError(HybridVBError):
    """The process group could not be set up (bad launcher environment, rendezvous failed)."""


def launched() -> bool:
    """True when the environment says this process is one of several (``WORLD_SIZE`` > 1)."""
    try:
        return int(os.environ.get("WORLD_SIZE", "1")) > 1
    except ValueError:
        raise DistributedError(f"WORLD_SIZE={os.environ['WORLD_SIZE']!r} is not an integer") \
            from None


def active() -> bool:
    """True when a process group is initialised."""
    return torch.distributed.is_available() and torch.distributed.is_initialized()


def init_from_env(device: str | torch.device = "cpu", timeout: timedelta | None = None
                  ) -> tuple[int, int]:
    """Join the process group the launcher describes; ``(rank, world_size)``.

    Single process (``WORLD_SIZE`` unset or 1): nothing is initialised, returns ``(0, 1)``.
    ``device`` picks the backend: nccl for a CUDA device, gloo otherwise. Raises
    :class:`DistributedError` (one line) when the environment is incomplete or the rendezvous
    fails within ``timeout`` (default :data:`TIMEOUT`, which also bounds every collective)."""
    if not launched():
        return 0, 1
    if active():
        return rank(), world_size()
    missing = [k for k in ("RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")
               if k not in os.environ]
    if missing:
        raise DistributedError(f"WORLD_SIZE > 1 but {', '.join(missing)} not set; launch with "
                               "torchrun --nproc_per_node N -m hybrid_vb.train ...")
    if not torch.distributed.is_available():
        raise DistributedError("this torch build has no torch.distributed")
    backend = "nccl" if torch.device(device).type == "cuda" else "gloo"
    try:
        torch.distributed.init_process_group(backend, init_method="env://",
                                             timeout=timeout or TIMEOUT)
    except Exception as exc:  # rendezvous / backend errors come in many types
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DistributedError(f"rank {os.environ['RANK']}: cannot join the {backend} process "
                               f"group: {msg}") from None
    return rank(), world_size()


def rank() -> int:
    """This process's global rank (0 when not distributed)."""
    return torch.distributed.get_rank() if active() else 0


def local_rank() -> int:
    """This process's rank on its node (``LOCAL_RANK``; 0 when not distributed)."""
    return int(os.environ.get("LOCAL_RANK", "0")) if active() else 0


def world_size() -> int:
    """Number of processes (1 when not distributed)."""
    return torch.distributed.get_world_size() if active() else 1


def wrap_model(module: torch.nn.Module) -> torch.nn.Module:
    """``module`` in :class:`~torch.nn.parallel.DistributedDataParallel` (gradients averaged over
    the ranks in backward); ``module`` itself when not distributed."""
    if not active():
        return module
    on_cuda = next(module.parameters()).is_cuda
    return torch.nn.parallel.DistributedDataParallel(
        module, device_ids=[local_rank()] if on_cuda else None)


def _device() -> torch.device:
    backend = torch.distributed.get_backend()
    return torch.device("cuda", local_rank()) if backend == "nccl" else torch.device("cpu")


def agree(flag: bool) -> bool:
    """Rank 0's ``flag`` on every rank (a broadcast), so that branches and loop exits are
    taken by all ranks together. Every rank must call it at the same point."""
    if not active():
        return flag
    t = torch.tensor([1 if flag else 0], dtype=torch.int32, device=_device())
    torch.distributed.broadcast(t, src=0)
    return bool(t.item())


def all_reduce_sum(t: torch.Tensor) -> torch.Tensor:
    """Sum of ``t`` over the ranks (a new tensor; ``t`` itself when not distributed).
    Not differentiable: pass detached values (counts, logged losses)."""
    if not active():
        return t
    out = t.detach().clone().to(_device())
    torch.distributed.all_reduce(out, op=torch.distributed.ReduceOp.SUM)
    return out.to(t.device)


def all_reduce_mean(t: torch.Tensor) -> torch.Tensor:
    """Mean of ``t`` over the ranks (``t`` itself when not distributed)."""
    if not active():
        return t
    return all_reduce_sum(t) / world_size()


def barrier() -> None:
    """Wait for every rank (no-op when not distributed)."""
    if active():
        torch.distributed.barrier()


def cleanup() -> None:
    """Destroy the process group, if any (call once at the end, on every rank)."""
    if active():
        torch.distributed.destroy_process_group()
