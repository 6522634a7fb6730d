"""The track ids of a stream that a tracker gave to someone else (:class:`JumpedIds`): the
keys the estimator tracks them under after a jump (:class:`~hybrid_vb.id_jumps.JumpGate`),
and the slots their earlier tracks held, kept out of the estimates from the jump on."""

from __future__ import annotations

from .id_jumps import JumpGate

#: the first key given to a track id that jumped (counting down: below any id a tracker gives)
FRESH_KEY = -(2 ** 62)


class JumpedIds:
    """Id -> key of a stream's tracks and the slots no one's (``camera``: the stream's level
    camera, ``intrinsics``, ``image_size``, ``camera_height``). Not ``enabled`` (the default:
    ``OnlineEstimator(jump_gate=...)``, ``smooth --jump-gate``), every id is its own key and
    nothing is judged."""

    def __init__(self, camera, enabled: bool = False):
        self.gate = (JumpGate(camera.intrinsics, camera.image_size[1], camera.camera_height)
                     if enabled else None)
        self.alias: dict[int, int] = {}  # id -> its key since it last jumped
        self.orphans: dict[int, int] = {}  # slot -> the step from which it is no one's
        self._fresh = 0

    def key(self, i: int) -> int:
        """The key track id ``i`` is estimated under."""
        return self.alias.get(i, i)

    def judge(self, stamp: float, boxes: dict, cut, slots: dict[int, int], step: int) -> None:
        """Judge a keyframe's ``boxes`` (id -> box, level, at ``stamp`` s; ``cut``: ids whose
        box the bottom border cut, or None); ``slots``: key -> slot of the tracks given one;
        ``step``: the keyframe's step. A jumped id gets a fresh key; its old slot is no
        one's from ``step`` on."""
        if self.gate is None:
            return
        for i in sorted(self.gate.judge(stamp, boxes, cut)):
            old = slots.get(self.key(i))
            if old is not None:
                self.orphans[old] = step
            self.alias[i] = FRESH_KEY - self._fresh
            self._fresh += 1

    def renumber(self, remap: dict[int, int]) -> None:
        """The slots renumbered (old -> new; a slot missing is given back)."""
        self.orphans = {remap[n]: t for n, t in self.orphans.items() if n in remap}

    def live(self, n: int) -> bool:
        """Slot ``n`` is someone's (not the earlier track of an id that jumped)."""
        return n not in self.orphans

    def columns(self, every: dict[int, int]):
        """``columns(t)``: ``every`` (slot -> column) less the slots no one's at step t."""
        if not self.orphans:
            return lambda t: every
        orphans = dict(self.orphans)
        return lambda t: {n: c for n, c in every.items() if orphans.get(n, t + 1) > t}
