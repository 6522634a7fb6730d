"""Track keys, network slots and graph nodes of one online run (:class:`TrackSlots`).

A track has a *key* (the caller's id), a *slot* (its column in the network's state, given out
in order of first appearance) and a *node* (its index in the window's graph: the key itself
where it lies in ``[0, SLOT)``, else a spare number counted down from ``SLOT - 1``). The
network reads the tracks in key order and the window orders its nodes and factors by node, so
a track's estimate depends on the keys alone, never on the order tracks appeared in.
"""

from __future__ import annotations

from .smoother import SLOT, Prediction


class TrackSlots:
    """The key -> slot -> node maps of one run; slots are never given back."""

    def __init__(self):
        self.slots: dict[int, int] = {}  # key -> slot
        self.node: list[int] = []  # slot -> node
        self.slot_of: dict[int, int] = {}  # node -> slot
        self._spare = SLOT - 1  # the next spare node (counting down)
        self._pending: list[int] = []  # keys given slots since the last take_pending()

    def slot(self, key: int) -> int:
        """The slot of track ``key`` (an int), given out on first use. Raises ValueError past
        ``SLOT`` tracks."""
        n = self.slots.get(key)
        if n is None:
            node = key if 0 <= key < SLOT and key not in self.slot_of else self._spare_node()
            n = self.slots[key] = len(self.slots)
            self.node.append(node)
            self.slot_of[node] = n
            self._pending.append(key)
        return n

    def take_pending(self) -> list[int]:
        """The keys given slots since the last call, in slot order (then forgotten)."""
        out, self._pending = self._pending, []
        return out

    def _spare_node(self) -> int:
        while self._spare in self.slot_of:
            self._spare -= 1
        if self._spare < 0:
            raise ValueError(f"more than {SLOT} tracks")
        return self._spare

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
