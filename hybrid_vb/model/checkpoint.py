"""Checkpoints: ``{"format", "state_dict", "config", "calibration", "meta"}`` with plain Python
values only, so ``torch.load(path, weights_only=True)`` reads them; the model is rebuilt from
the config."""

from __future__ import annotations

import errno
import re
import warnings
from pathlib import Path

import torch

from ..errors import ConfigError
from .config import ModelConfig, TrainConfig, range_problems, type_problems, unknown_fields

CHECKPOINT_FORMAT = "hybrid_vb.checkpoint/1"
#: the networks a checkpoint's ``config.model.kind`` names (:func:`build_model`)
MODEL_KINDS = ("viewbirdiformer", "transmotion")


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


def load_checkpoint(path, plain: bool = False, name: str = "--checkpoint", require=()
                    ) -> tuple[torch.nn.Module, TrainConfig, dict, dict]:
    """``(model in eval mode, train config, calibration dict, meta dict)``; a bad file raises
    :class:`ConfigError` with one line. With ``config.model.mirror_average`` the model is the
    network wrapped in :class:`~hybrid_vb.model.mirror.MirrorAveraged` (inference), unless
    ``plain`` (the bare network, e.g. to train from). Non-finite weights, and model settings
    out of range (``position_scale`` <= 0, ``keep_frames`` < 1, ``dropout`` outside [0, 1)),
    are refused. A checkpoint with ``members`` is an
    :class:`~hybrid_vb.model.ensemble.Ensemble` of them (each wrapped likewise; ``plain``: an
    ensemble of bare networks). ``name``: the option the path came from, first in every error
    (``""``: the path alone, for a positional argument). ``require``: config fields the caller
    cannot take a default for (calibration: the scene, split and condition its val data is
    rendered from); an older checkpoint's other missing fields take their defaults. Fields the
    config does not know (a newer version's) are dropped with a one-line warning on stderr."""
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
    raw = blob.get("config")
    try:
        if not isinstance(raw, dict):
            raise TypeError(f"a {type(raw).__name__}, not a dict")
        if not isinstance(raw.get("model", {}), dict):
            raise TypeError(f"its 'model' is a {type(raw['model']).__name__}, not a dict")
        cfg = TrainConfig.from_dict(raw)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(f"{label}: its training config is missing or malformed "
                          f"({type(exc).__name__}: {str(exc)[:100]})") from None
    bad = type_problems(cfg) or range_problems(cfg.model)
    if bad:
        raise ConfigError(f"{label}: its training config is malformed: {', '.join(bad[:3])}"
                          + (f" and {len(bad) - 3} more" if len(bad) > 3 else ""))
    if cfg.model.kind not in MODEL_KINDS:
        raise ConfigError(f"{label}: unknown model kind '{cfg.model.kind}' in its config "
                          f"({' or '.join(MODEL_KINDS)} expected)")
    lacking = [k for k in require if k not in raw]
    if lacking:
        raise ConfigError(f"{label}: its training config has no {', '.join(lacking)} (no "
                          "default would be right: the data the model was trained on)")
    calib, meta = blob.get("calibration", {}), blob.get("meta", {})
    for key, value in (("calibration", calib), ("meta", meta)):
        if not isinstance(value, dict):
            raise ConfigError(f"{label}: its '{key}' is a {type(value).__name__}, not a dict")
    unknown = unknown_fields(raw) + _check_calibration(calib, label)
    if "state_dict" not in blob:
        raise ConfigError(f"{label}: holds no weights ('state_dict')")
    members = blob.get("members", [])
    if not isinstance(members, list):
        raise ConfigError(f"{label}: 'members' is not a list of weights")
    nets = []
    for i, sd in enumerate([blob["state_dict"]] + members):
        try:
            net = build_model(cfg.model)
        except (AssertionError, TypeError, ValueError, RuntimeError, ZeroDivisionError) as exc:
            said = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:100]
            raise ConfigError(f"{label}: its model config builds no network ({said})") from None
        try:
            net.load_state_dict(sd)
        except (RuntimeError, TypeError, AttributeError) as exc:
            what = "weights" if i == 0 else f"member {i}'s weights"
            raise ConfigError(f"{label}: {what} do not fit the config "
                              f"({_first_problem(exc)})") from None
        for key, value in net.state_dict().items():  # NaN weights load, then every output NaN
            if value.is_floating_point() and not bool(torch.isfinite(value).all()):
                what = "weights" if i == 0 else f"member {i}'s weights"
                n = int((~torch.isfinite(value)).sum())
                raise ConfigError(f"{label}: {what} hold non-finite values ({key}: {n} of "
                                  f"{value.numel()} entries NaN or inf; a damaged file?)")
        net.eval()
        if cfg.model.mirror_average and not plain:
            from .mirror import MirrorAveraged

            net = MirrorAveraged(net).eval()
        nets.append(net)
    if unknown:
        _warn_once(path, f"{label}: holds fields this version of hybrid_vb does not know, "
                   f"ignored: {', '.join(unknown[:8])}" + (" ..." if len(unknown) > 8 else "")
                   + " (written by another version?)")
    if len(nets) == 1:
        model = nets[0]
    else:
        from .ensemble import Ensemble

        model = Ensemble(nets).eval()
    return model, cfg, dict(calib), dict(meta)


def _check_calibration(calib: dict, label: str) -> list[str]:
    """A one-line :class:`ConfigError` unless each smoother calibration ``calib`` holds is a
    dict that makes a :class:`~hybrid_vb.smoother.SmootherConfig`; returns the names of its
    fields that config does not know (``smoother.NAME``), which ``from_dict`` drops."""
    from dataclasses import fields

    from ..smoother_config import SmootherConfig

    names = {f.name for f in fields(SmootherConfig)}
    unknown = []
    for key in ("smoother", "smoother_one_step"):
        if key not in calib:
            continue
        c = calib[key]
        if not isinstance(c, dict):
            raise ConfigError(f"{label}: its calibration's '{key}' is a {type(c).__name__}, "
                              "not a dict (recalibrate it: python -m hybrid_vb.calibration)")
        try:
            SmootherConfig.from_dict(c)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{label}: its calibration's '{key}' is malformed "
                              f"({str(exc)[:100]})") from None
        unknown += [f"calibration.{key}.{k}" for k in c if k not in names]
    return unknown


def _first_problem(exc: BaseException) -> str:
    """The first of the problems torch's ``load_state_dict`` error lists (its first line says
    only "Error(s) in loading state_dict for ViewBirdiformer:"), with how many more."""
    lines = [ln.strip() for ln in str(exc).strip().splitlines() if ln.strip()]
    if not lines:
        return type(exc).__name__
    details = lines[1:] or lines[:1]
    first = details[0]
    m = re.match(r"size mismatch for (\S+): copying a param with shape torch\.Size\((\[.*?\])\) "
                 r"from checkpoint, the shape in current model is torch\.Size\((\[.*?\])\)", first)
    if m:
        first = f"{m[1]}: shape {m[2]} in the file, {m[3]} in the model its config builds"
    elif len(first) > 140:
        first = first[:137] + "..."
    more = len(details) - 1
    return first + (f"; and {more} more problem{'s' if more > 1 else ''}" if more else "")


_WARNED: set = set()


def _warn_once(path: Path, text: str) -> None:
    """``warning: TEXT`` on stderr, once per file (a command may load a checkpoint twice)."""
    import sys

    key = (str(Path(path).resolve()), text)
    if key not in _WARNED:
        _WARNED.add(key)
        print(f"warning: {text}", file=sys.stderr)
