"""The tracks' slots of the online estimator (:class:`SlotsMixin`, a base of
:class:`~hybrid_vb.online.OnlineCore`): a slot given to each new key, slots reserved up front,
dead slots given back (:mod:`hybrid_vb.slot_retire`), and the network's state grown by the
slots given out since the last step (a returning key's packed row restored)."""

from __future__ import annotations

import numpy as np

from .model.stream_engine import grow_state
from .slot_retire import retire_dead, with_rows


class SlotsMixin:
    """Slot upkeep of an :class:`~hybrid_vb.online.OnlineCore`: it reads and edits ``tracks``
    (:class:`~hybrid_vb.track_slots.TrackSlots`), ``heights``, ``net``, ``st`` and
    ``_retired_rows`` (key -> the packed state row of a retired track)."""

    _retired_rows: dict[int, np.ndarray]

    def slot(self, key: int) -> int:
        """The slot of track ``key`` (an int), given out on first use."""
        n = self.tracks.slot(key)
        self.drop_forgotten()
        return n

    def drop_forgotten(self) -> None:
        """Drop what is kept of the retired keys the slots forgot (their nodes may be another
        track's now)."""
        for old, node in self.tracks.take_forgotten():
            self._retired_rows.pop(old, None)
            self.heights.samples.pop(node, None)
            self.aspects.forget(node)

    def retire_dead(self, min_dead: int | None = None) -> dict[int, int] | None:
        """Give back the slots nothing reads any more (:func:`hybrid_vb.slot_retire.
        retire_dead`); returns old slot -> new slot of those kept (None: nothing changed)."""
        return retire_dead(self, min_dead)

    def reserve(self, keys) -> None:
        """Give slots to ``keys`` now, in this order (a file's columns: slot = column)."""
        for k in keys:
            self.tracks.slot(int(k))

    @property
    def slot_of(self) -> dict[int, int]:
        """Node -> slot."""
        return self.tracks.slot_of

    def _grow(self) -> None:
        pending = self.tracks.take_pending()
        if not pending:
            return
        self.net.grow(pending)
        if self.st is not None:
            blank = self.net.blank(len(pending))
            back = [(i, self._retired_rows.pop(k)) for i, k in enumerate(pending)
                    if k in self._retired_rows]
            self.st = grow_state(self.st, with_rows(blank, back) if back else blank)
