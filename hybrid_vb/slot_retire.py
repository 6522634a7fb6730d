"""Giving back the slots of tracks a live :class:`~hybrid_vb.online.OnlineCore` no longer
holds, so that a stream whose tracker hands out new ids for hours keeps the per-step work of
the tracks it holds (:meth:`OnlineCore.retire_dead`, called by the live
:class:`~hybrid_vb.stream.OnlineEstimator`).

A slot is *dead* when nothing reads it: the network has forgotten its track (``has_state``
False: unseen for ``keep_frames`` steps), no kept frame of boxes observes it, the window holds
no node of it, and the last record has no estimate of it. An inactive slot's state never
changes (:mod:`hybrid_vb.model.stream_engine`), so a dead slot's row is packed away
(:func:`pack_row`, 13 numbers) under its key and put back if the key returns
(:func:`with_rows`): the track meets exactly the state it would have met in its old slot, and
the estimates are those of a run that never retired anything.
"""

from __future__ import annotations

import numpy as np
import torch

from .model.rollout import State
from .model.stream_engine import _TRACK_STATE

#: retire once at least this many slots are dead and they are at least as many as the rest
MIN_DEAD = 256


def dead_slots(core) -> list[int]:
    """The slots of ``core`` (an OnlineCore) that nothing reads (see the module)."""
    st, N = core.st, core.net.N
    if st is None or N == 0:
        return []
    held = st.has_state[0].numpy().copy()
    for _, obs in core.net._frames.values():
        held |= obs[0].numpy()
    slot_of = core.tracks.slot_of
    if core.sm is not None:
        for nodes in core.sm.tracks.values():
            for m in nodes:
                n = slot_of.get(m)
                if n is not None:
                    held[n] = True
    if core.last is not None:
        for d in (core.last.positions, core.last.positions_cov, core.last.rel_cov):
            held[list(d)] = True
    return [int(n) for n in np.flatnonzero(~held)]


def pack_row(st: State, n: int) -> np.ndarray:
    """Slot ``n``'s per-track state as 13 float64 numbers (``_TRACK_STATE``'s fields in order:
    pos 2, pos_cov 4, vel 2, has_state, has_vel, last_obs, pos_std, vel_std; exact for the
    float32, bool and frame-index values they hold)."""
    return np.concatenate([getattr(st, f)[0, n].double().reshape(-1).numpy()
                           for f in _TRACK_STATE])


def with_rows(blank: dict[str, torch.Tensor], rows: list[tuple[int, np.ndarray]]) -> dict:
    """``blank`` (:meth:`StreamEngine.blank`, [1 x k x ...] per field) with the rows ``(i,
    packed)`` put back at positions i."""
    out = {f: v.clone() for f, v in blank.items()}
    for i, row in rows:
        at = 0
        for f in _TRACK_STATE:
            cell = out[f][0, i]
            size = max(cell.numel(), 1)
            vals = torch.from_numpy(row[at:at + size].copy()).reshape(cell.shape)
            out[f][0, i] = vals.to(cell.dtype)
            at += size
    return out


def select_state(st: State, keep: torch.Tensor) -> State:
    """``st`` with its per-track fields reduced to the slots ``keep`` (in that order)."""
    kw = {f: getattr(st, f) for f in st.__dataclass_fields__}
    for f in _TRACK_STATE:
        kw[f] = kw[f][:, keep]
    return State(**kw)


def remap_record(rec, remap: dict[int, int]):
    """``rec`` (a FrameRecord or None) with its slot-keyed dicts keyed by the new slots."""
    if rec is None:
        return None
    for name in ("positions", "positions_cov", "rel_cov"):
        setattr(rec, name, {remap[n]: v for n, v in getattr(rec, name).items()})
    return rec


def retire_dead(core, min_dead: int | None = None) -> dict[int, int] | None:
    """Retire ``core``'s dead slots once at least ``min_dead`` (default :data:`MIN_DEAD`) are
    dead and they are no fewer than the rest: their rows kept by key
    (``core._retired_rows``), the slots renumbered in order in the track maps, the network's
    kept frames, its state and the last record.
    Returns old slot -> new slot of the slots kept (None: nothing changed). Only between
    steps with no slot given out since the last one; never with a batch (a file's slots are
    its columns)."""
    min_dead = MIN_DEAD if min_dead is None else min_dead
    if core._want_batch or core.tracks.has_pending or core.net.N < min_dead:
        return None  # (fewer slots than min_dead: none to count, every keyframe of a usual run)
    dead = dead_slots(core)
    if len(dead) < max(min_dead, core.net.N - len(dead)):
        return None
    for n in dead:
        core._retired_rows[core.tracks.key[n]] = pack_row(core.st, n)
    remap = core.tracks.retire(dead)
    core.drop_forgotten()  # beyond track_slots.MAX_RETIRED
    keep = torch.tensor(sorted(remap, key=remap.get), dtype=torch.int64)
    core.net.keep_slots(keep)
    core.st = select_state(core.st, keep)
    core.last = remap_record(core.last, remap)
    return remap
