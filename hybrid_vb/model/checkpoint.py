"""Checkpoints: ``{"format", "state_dict", "config", "calibration", "meta"}`` with plain Python
values only, so ``torch.load(path, weights_only=True)`` reads them; the model is rebuilt from
the config."""

from __future__ import annotations

import errno
import warnings
from pathlib import Path

import torch

from ..errors import ConfigError
from .config import ModelConfig, TrainConfig

CHECKPOINT_FORMAT = "hybrid_vb.checkpoint/1"


def build_model(cfg: ModelConfig) -> torch.nn.Module:
    if cfg.kind == "viewbirdiformer":
        from .net import ViewBirdiformer

        return ViewBirdiformer(cfg)
    if cfg.kind == "transmotion":
        from .transmotion import TransMotion

        return TransMotion(cfg)
    raise ConfigError(f"unknown model kind '{cfg.kind}'")


def save_checkpoint(path, model, train_cfg: TrainConfig, calibration: dict | None = None,
                    meta: dict | None = None) -> Path:
    """Write atomically (temporary file + rename; a failed write, a full disk say, raises an
    ``OSError`` naming ``path`` and leaves an existing file as it was). The same arguments give
    the same bytes, whatever the path (what ``checkpoint_id``'s sha256 relies on). A
    :class:`~hybrid_vb.model.mirror.MirrorAveraged` model is saved as its network (the config
    says whether to wrap it); an :class:`~hybrid_vb.model.ensemble.Ensemble` as its first
    member's weights (``state_dict``) and the others' (``members``)."""
    from ..npzio import write_atomic
    from .ensemble import bare

    def weights(net):
        return {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}

    nets = bare(model)
    path = Path(path)
    blob = {"format": CHECKPOINT_FORMAT, "state_dict": weights(nets[0]),
            "config": train_cfg.to_dict(), "calibration": dict(calibration or {}),
            "meta": dict(meta or {})}
    if len(nets) > 1:
        blob["members"] = [weights(n) for n in nets[1:]]

    def write(fh):  # through the handle: torch names the zip's folder 'archive/', not tmp's
        try:
            torch.save(blob, fh)
        except RuntimeError as exc:  # torch's zip writer wraps the failed write (ENOSPC, EFBIG)
            if isinstance(exc.__context__, OSError):
                raise exc.__context__ from None
            if "inline_container" in str(exc) or "PytorchStreamWriter" in str(exc):
                raise OSError(errno.EIO, "torch.save could not write it (a full disk?)") from None
            raise

    write_atomic(path, write, binary=True)  # a temporary file, then os.replace
    return path


def load_checkpoint(path, plain: bool = False, name: str = "--checkpoint"
                    ) -> tuple[torch.nn.Module, TrainConfig, dict, dict]:
    """``(model in eval mode, train config, calibration dict, meta dict)``; a bad file raises
    :class:`ConfigError` with one line. With ``config.model.mirror_average`` the model is the
    network wrapped in :class:`~hybrid_vb.model.mirror.MirrorAveraged` (inference), unless
    ``plain`` (the bare network, e.g. to train from). A checkpoint with ``members`` is an
    :class:`~hybrid_vb.model.ensemble.Ensemble` of them (each wrapped likewise; ``plain``: an
    ensemble of bare networks). ``name``: the option the path came from, first in every error
    (``""``: the path alone, for a positional argument)."""
    path = Path(path)
    label = f"{name} {path}" if name else str(path)
    if path.is_dir():
        raise ConfigError(f"{label}: is a folder, not a checkpoint file")
    if not path.is_file():
        raise ConfigError(f"{label}: no such file")
    try:
        with warnings.catch_warnings():  # torch's warnings about the file: the error says it
            warnings.simplefilter("ignore")
            blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        said = (str(exc).strip().splitlines() or [""])[0]
        said = said.split(". ")[0][:100]  # torch's first sentence, not its advice
        if isinstance(exc, PermissionError):
            raise ConfigError(f"{label}: cannot be read ({exc.strerror})") from None
        if said.startswith("[enforce fail") or isinstance(
                exc, (KeyError, EOFError, OSError, RuntimeError)):
            # torch's internals ('KeyError: 101'; a cut zip: 'OSError: [Errno 22] Invalid
            # argument', 'RuntimeError: PytorchStreamReader failed ...'), not words for the user
            raise ConfigError(f"{label}: not a readable checkpoint (not a file torch.save "
                              "wrote, or a damaged or truncated one)") from None
        raise ConfigError(f"{label}: not a readable checkpoint (a file torch.save "
                          f"wrote is expected; torch.load: {type(exc).__name__}"
                          f"{': ' + said if said else ''})") from None
    if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"{label}: not a hybrid_vb checkpoint")
    try:
        cfg = TrainConfig.from_dict(blob["config"])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(f"{label}: its training config is missing or malformed "
                          f"({type(exc).__name__}: {str(exc)[:100]})") from None
    if "state_dict" not in blob:
        raise ConfigError(f"{label}: holds no weights ('state_dict')")
    members = blob.get("members", [])
    if not isinstance(members, list):
        raise ConfigError(f"{label}: 'members' is not a list of weights")
    nets = []
    for i, sd in enumerate([blob["state_dict"]] + members):
        net = build_model(cfg.model)
        try:
            net.load_state_dict(sd)
        except (RuntimeError, TypeError, AttributeError) as exc:
            what = "weights" if i == 0 else f"member {i}'s weights"
            raise ConfigError(f"{label}: {what} do not fit the config "
                              f"({str(exc).splitlines()[0]})") from None
        net.eval()
        if cfg.model.mirror_average and not plain:
            from .mirror import MirrorAveraged

            net = MirrorAveraged(net).eval()
        nets.append(net)
    if len(nets) == 1:
        model = nets[0]
    else:
        from .ensemble import Ensemble

        model = Ensemble(nets).eval()
    return model, cfg, dict(blob.get("calibration", {})), dict(blob.get("meta", {}))
