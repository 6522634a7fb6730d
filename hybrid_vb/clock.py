"""The frame-rate rule of FORMAT.md for a live stream: which arriving frames are keyframes.

The network steps :data:`~hybrid_vb.framerate.NETWORK_DT` (0.4 s). A file picks, for every
step time ``k * 0.4 s``, the input frame nearest to it (:func:`~hybrid_vb.framerate.
plan_keyframes`, within :data:`TOLERANCE` = 0.02 s). A stream cannot look ahead, so
:class:`KeyframeClock` decides causally, frame by frame:

1. The first frame (after construction or :meth:`KeyframeClock.reset`) is keyframe 0 and
   starts the clock: step k is due at ``t_0 + k * 0.4 s``.
2. A frame earlier than the due time minus the tolerance is no keyframe.
3. A frame within the tolerance of the due time is the keyframe — unless the next frame, one
   spacing later (the spacing of this frame and the last), would lie nearer to the due time:
   then it waits for that frame (at 60 fps the frame 1/60 s before a step is skipped for
   the one on it). For a stream at a constant rate this is the file's "nearest frame".
4. A frame later than the due time plus the tolerance (the step's frame was dropped or came
   late) is taken as that step's keyframe, and the clock starts again from it: the following
   steps are due 0.4 s after it. The network then sees one step longer than 0.4 s; the
   estimate states how far off (``offset``).

For the rates a file serves (any rate whose frames lie within 0.02 s of every step: 25 and
30 fps, 2.5 Hz itself, 5 and 10 Hz) rules 1-3 pick exactly the file's keyframes.
"""

from __future__ import annotations

from dataclasses import dataclass

from .framerate import NETWORK_DT, TIME_TOLERANCE

TOLERANCE = TIME_TOLERANCE * NETWORK_DT  # s (0.02 s), as plan_keyframes computes it


@dataclass(frozen=True)
class Tick:
    """The clock's decision for one frame: ``keyframe``; ``step`` (the network step it is the
    keyframe of, or the next one due); ``offset`` (s, timestamp minus that step's due time);
    ``late`` (rule 4: the clock starts again at this frame)."""

    keyframe: bool
    step: int
    offset: float
    late: bool = False


class KeyframeClock:
    """Causal keyframe choice (module docstring). :meth:`decide` reads the state only;
    :meth:`commit` applies a decision: a caller can refuse a frame in between and leave the
    clock as it was."""

    def __init__(self, step: float = NETWORK_DT, tolerance: float = TOLERANCE):
        self.step = float(step)
        self.tolerance = float(tolerance)
        self.reset()

    def reset(self) -> None:
        self.last: float | None = None  # timestamp of the last frame (s)
        self.next_step = 0  # the network step due next
        self._anchor = (0.0, 0)  # (time, step) the due times count from

    def due(self, k: int) -> float:
        """Due time (s) of step k."""
        t0, k0 = self._anchor
        return t0 + (k - k0) * self.step

    def decide(self, timestamp: float) -> Tick:
        """The decision for a frame at ``timestamp`` (s, after the last frame's)."""
        k = self.next_step
        if self.last is None:
            return Tick(True, 0, 0.0)
        off = timestamp - self.due(k)
        tol = self.tolerance
        if off < -tol:
            return Tick(False, k, off)
        if off <= tol:
            spacing = timestamp - self.last
            return Tick(not abs(off + spacing) < abs(off), k, off)
        return Tick(True, k, off, late=True)

    def commit(self, timestamp: float, tick: Tick) -> None:
        """Apply ``tick`` (from :meth:`decide` with the same ``timestamp``)."""
        if self.last is None:
            self._anchor = (float(timestamp), 0)
        elif tick.late:
            self._anchor = (float(timestamp), tick.step)
        self.last = float(timestamp)
        if tick.keyframe:
            self.next_step = tick.step + 1
