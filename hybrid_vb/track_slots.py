"""Track keys, network slots and graph nodes of one online run (:class:`TrackSlots`).

A track has a *key* (the caller's id), a *slot* (its column in the network's state, given out
in order of first appearance) and a *node* (its index in the window's graph: the key itself
where it lies in ``[0, SLOT)``, else a spare number counted down from ``SLOT - 1``). The
network reads the tracks in key order and the window orders its nodes and factors by node, so
a track's estimate depends on the keys alone, never on the order tracks appeared in.

A live stream's tracker hands out new ids for as long as it runs. :meth:`TrackSlots.retire`
takes the slots of tracks nothing holds any more (the caller says which) out of the layout, so
the slots, and with them the network's per-step work, stay as many as the tracks still held;
a retired key keeps its node (reserved) until it comes back or, when the nodes run out
(``SLOT`` of them) or more than :data:`MAX_RETIRED` keys are retired, the oldest retired key
is forgotten (:meth:`take_forgotten`): what is kept of a track (about 3.5 kB for one seen up
to 30 frames: its height and box-shape samples, at most 500 each, and its packed network row;
``python scripts/stream_memory.py --keyframes 600``: 3.49 kB per new id) stays bounded on a
stream that runs for days.
"""

from __future__ import annotations

from .smoother import SLOT, Prediction

#: retired keys kept (oldest forgotten beyond): a key that comes back after this many others
#: were retired starts afresh
MAX_RETIRED = 10_000


class TrackSlots:
    """The key -> slot -> node maps of one run; slots are given back only by :meth:`retire`."""

    def __init__(self):
        self.slots: dict[int, int] = {}  # key -> slot
        self.node: list[int] = []  # slot -> node
        self.key: list[int] = []  # slot -> key
        self.slot_of: dict[int, int] = {}  # node -> slot
        self.retired: dict[int, int] = {}  # key -> node, of keys retired (oldest first)
        self._reserved: set[int] = set()  # the nodes of retired keys
        self._forgotten: list[tuple[int, int]] = []  # (key, node) since take_forgotten()
        self._spare = SLOT - 1  # the next spare node (counting down)
        self._pending: list[int] = []  # keys given slots since the last take_pending()

    def slot(self, key: int) -> int:
        """The slot of track ``key`` (an int), given out on first use (a retired key gets its
        node back). Raises ValueError past ``SLOT`` tracks held at once."""
        n = self.slots.get(key)
        if n is None:
            node = self.retired.pop(key, None)
            if node is not None:
                self._reserved.discard(node)
            elif 0 <= key < SLOT and key not in self.slot_of and key not in self._reserved:
                node = key
            else:
                node = self._spare_node()
            n = self.slots[key] = len(self.slots)
            self.node.append(node)
            self.key.append(key)
            self.slot_of[node] = n
            self._pending.append(key)
        return n

    def retire(self, slots) -> dict[int, int]:
        """Take ``slots`` out of the layout (their keys keep their nodes, reserved); the
        others are renumbered in order. Returns old slot -> new slot of those kept. Call only
        with nothing pending (:meth:`take_pending` since the last :meth:`slot`)."""
        assert not self._pending, "retire with slots pending"
        gone = set(slots)
        keep = [n for n in range(len(self.node)) if n not in gone]
        for n in sorted(gone):
            key, node = self.key[n], self.node[n]
            self.retired[key] = node
            self._reserved.add(node)
            del self.slots[key]
        while len(self.retired) > MAX_RETIRED:
            self._forget_oldest()
        self.node = [self.node[n] for n in keep]
        self.key = [self.key[n] for n in keep]
        self.slots = {k: i for i, k in enumerate(self.key)}
        self.slot_of = {m: i for i, m in enumerate(self.node)}
        return {n: i for i, n in enumerate(keep)}

    def take_forgotten(self) -> list[tuple[int, int]]:
        """The ``(key, node)`` of retired keys forgotten since the last call (their nodes were
        given to new keys: whatever was kept by node for them must go), then forgotten."""
        out, self._forgotten = self._forgotten, []
        return out

    @property
    def has_pending(self) -> bool:
        """Whether keys were given slots since the last :meth:`take_pending`."""
        return bool(self._pending)

    def take_pending(self) -> list[int]:
        """The keys given slots since the last call, in slot order (then forgotten)."""
        out, self._pending = self._pending, []
        return out

    def _spare_node(self) -> int:
        while self._spare >= 0 and (self._spare in self.slot_of or self._spare in self._reserved):
            self._spare -= 1
        if self._spare >= 0:
            return self._spare
        if not self.retired:
            raise ValueError(f"more than {SLOT} tracks held at once")
        return self._forget_oldest()

    def _forget_oldest(self) -> int:
        """Forget the oldest retired key (:meth:`take_forgotten` reports it); its node."""
        key = next(iter(self.retired))
        node = self.retired.pop(key)
        self._reserved.discard(node)
        self._forgotten.append((key, node))
        return node

    def by_node(self, d: dict) -> dict:
        """Slot-keyed ``d`` keyed by node, in node order (the order the window adds them)."""
        return dict(sorted((self.node[n], v) for n, v in d.items()))

    def by_slot(self, d: dict) -> dict:
        """Node-keyed ``d`` keyed by slot."""
        return {self.slot_of[m]: v for m, v in d.items()}

    def node_prediction(self, pred: Prediction, active: list[int]) -> Prediction:
        """``pred`` (over slots) indexed by node, for the ``active`` slots (what the window
        reads)."""
        def by_node(a):
            return {self.node[n]: a[n] for n in active}

        return Prediction(ego=pred.ego, ego_cov=pred.ego_cov, pos=by_node(pred.pos),
                          pos_cov=by_node(pred.pos_cov), vel=by_node(pred.vel),
                          vel_cov=by_node(pred.vel_cov), active=by_node(pred.active))
