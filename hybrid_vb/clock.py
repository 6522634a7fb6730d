"""The frame-rate rule of FORMAT.md for a live stream: which arriving frames are keyframes.

The network steps :data:`~hybrid_vb.framerate.NETWORK_DT` (0.4 s). A file picks, for every
step time ``k * 0.4 s``, the input frame nearest to it (:func:`~hybrid_vb.framerate.
plan_keyframes`, within :data:`TOLERANCE` = 0.02 s). A stream cannot look ahead, so
:class:`KeyframeClock` decides causally, frame by frame:

1. The first frame (after construction or :meth:`KeyframeClock.reset`) is keyframe 0 and
   starts the clock: step k is due at ``t_0 + k * 0.4 s``.
2. A frame earlier than the due time minus the tolerance is no keyframe — unless the stream
   is sparse (this frame at least half a step after the last) and the frame is at most
   :data:`EARLY_S` early while the next one, one spacing later, would come later by more
   than this one is early (plus the tolerance): then it is the keyframe, and the clock keeps
   its due times (a 2.5 Hz stream with jitter loses no step; before, a frame 30 ms early was
   dropped and the step taken 0.4 s late).
3. A frame within the tolerance of the due time is the keyframe — unless the next frame, one
   spacing later (the spacing of this frame and the last), would lie nearer to the due time:
   then it waits for that frame (at 60 fps the frame 1/60 s before a step is skipped for
   the one on it). For a stream at a constant rate this is the file's "nearest frame".
4. A frame later than the due time plus the tolerance (the step's frame was dropped or came
   late) is taken as that step's keyframe; more than :data:`EARLY_S` late, the clock starts
   again from it: the following steps are due 0.4 s after it (less late, it keeps its due
   times, as for an early frame: jitter does not move the grid). The network then sees one
   step longer than 0.4 s; the estimate states how far off (``offset``).

For the rates a file serves (any rate whose frames lie within 0.02 s of every step: 25 and
30 fps, 2.5 Hz itself, 5 and 10 Hz) rules 1-3 pick exactly the file's keyframes (a served
rate's next frame lies within the tolerance, so rule 2's exception never fires). The
comparisons allow :data:`EPS` for timestamps computed in floating point (1.18 is 0.02 s
before the step due at 3 * 0.4 = 1.2000000000000002).
"""

from __future__ import annotations

from dataclasses import dataclass

from .framerate import NETWORK_DT, TIME_TOLERANCE

TOLERANCE = TIME_TOLERANCE * NETWORK_DT  # s (0.02 s), as plan_keyframes computes it
#: a keyframe this late (s) after its step's due time is a gap worth a warning: half a step
GAP_WARN_S = 0.2
RESET_HINT_S = 10.0  # a gap this long (s) also suggests reset(): the crowd in view is another
#: late keyframes in a row (each past the tolerance) that say the rate misses the steps
RATE_WARN_STEPS = 3
#: s: the most a sparse stream's frame may come before its step's due time and still be its
#: keyframe (rule 2), and the most a late keyframe may come after it and keep the due times
#: (rule 4)
EARLY_S = 0.08
EPS = 1e-9  # s: floating-point slack of the time comparisons
#: s: a gap, or a steady rate, whose frames come this far apart adds :data:`SECONDS_NOTE`:
#: stamps in milliseconds put the frames of a camera up to 250 fps at least this far apart,
#: while a stream stamped in seconds is not this sparse unless it stopped (a 1 Hz stream's
#: gaps go without the note)
MS_HINT_S = 4.0
#: what a warning adds for frames :data:`MS_HINT_S` or more apart
SECONDS_NOTE = " (timestamps are in seconds: stamps in milliseconds make every step a gap)"


@dataclass(frozen=True)
class Tick:
    """The clock's decision for one frame: ``keyframe``; ``step`` (the network step it is the
    keyframe of, or the next one due); ``offset`` (s, timestamp minus that step's due time);
    ``late`` (rule 4: past the tolerance; more than :data:`EARLY_S` late, the clock starts
    again at this frame)."""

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
        tol = self.tolerance + EPS
        spacing = timestamp - self.last
        if off < -tol:
            early = (spacing >= 0.5 * self.step - EPS and off >= -EARLY_S - EPS
                     and abs(off + spacing) > abs(off) + tol)
            return Tick(early, k, off)
        if off <= tol:
            return Tick(not abs(off + spacing) < abs(off), k, off)
        return Tick(True, k, off, late=True)

    def commit(self, timestamp: float, tick: Tick) -> None:
        """Apply ``tick`` (from :meth:`decide` with the same ``timestamp``)."""
        if self.last is None:
            self._anchor = (float(timestamp), 0)
        elif tick.late and tick.offset > EARLY_S + EPS:
            self._anchor = (float(timestamp), tick.step)
        self.last = float(timestamp)
        if tick.keyframe:
            self.next_step = tick.step + 1


class LateKeyframes:
    """What a stream's late keyframes say (the warnings of
    :class:`~hybrid_vb.stream.OnlineEstimator`), fed every frame after the first (:meth:`see`):

    - a keyframe :data:`GAP_WARN_S` or more late is a gap (frames missing), said each time,
      except one that goes on a steady run of gaps (the keyframe before was a gap too, and
      this one is as far from its keyframe before, within the tolerance): a stream slower
      than the steps, or stamped in milliseconds, is said once as a rate, not as a gap a step;
    - :data:`RATE_WARN_STEPS` keyframes in a row late past the tolerance (or the gaps of a
      steady run) are a rate that misses the steps, said once (a file at that rate is refused:
      :func:`~hybrid_vb.framerate.plan_keyframes`). Its advice follows the spacings of the
      run's frames: all within the tolerance of each other, the rate itself misses the steps;
      further apart, the timestamps jitter by more than the tolerance (a 10 Hz stream with
      +-30 ms of jitter, which keeps nearly every step, is told to steady its stamps, not to
      change its rate);
    - a gap or a steady rate whose frames came :data:`MS_HINT_S` or more after the frame
      before adds that timestamps are seconds (:data:`SECONDS_NOTE`).

    A dropped frame at 25 fps makes one late keyframe, which says nothing."""

    def __init__(self, tolerance: float = TOLERANCE, step: float = NETWORK_DT):
        self.tolerance, self.step = float(tolerance), float(step)
        #: (timestamp, offset, s from the keyframe before, a gap) of the late keyframes in a row
        self.run: list[tuple[float, float, float, bool]] = []
        self.spread = _NONE  # (min, max, sum, count) of the frame spacings of the run
        self.rate_said = False
        self.last_key: float | None = None  # timestamp of the last keyframe
        self._step = _NONE  # (min, max, sum, count) of the frame spacings since it

    def see(self, timestamp: float, tick: Tick, spacing: float) -> tuple[str, str] | None:
        """``("gap" | "rate", message)`` for the frame at ``timestamp`` (s; any frame after
        the first; ``spacing``: s since the frame before, and ``tick`` the clock's decision),
        or None."""
        if self.last_key is None:  # the frame before is the first: keyframe 0
            self.last_key = timestamp - spacing
        self._step = _joined(self._step, (spacing, spacing, spacing, 1))
        if not tick.keyframe:
            return None
        step, self._step = self._step, _NONE
        apart, self.last_key = timestamp - self.last_key, timestamp
        if not tick.late:
            self.run = []
            return None
        gap = tick.offset >= GAP_WARN_S
        after_gap = bool(self.run) and self.run[-1][3]
        if gap and not (after_gap and abs(apart - self.run[-1][2]) <= self.tolerance + EPS):
            self.run, self.spread = [(timestamp, tick.offset, apart, True)], step
            return "gap", self._gap_text(timestamp, tick.offset, spacing)
        if after_gap and not gap:  # late after a gap: a run of its own
            self.run = []
        self.spread = _joined(self.spread, step) if self.run else step
        self.run.append((timestamp, tick.offset, apart, gap))
        if self.rate_said or len(self.run) < RATE_WARN_STEPS:
            return None
        self.rate_said = True
        return "rate", self._rate_text()

    def _gap_text(self, timestamp: float, offset: float, spacing: float) -> str:
        return (f"frame at {timestamp:g} s comes {_fixed(offset, 2)} s after its "
                f"{self.step:g} s step was due (frames missing?): the network takes the gap "
                "as one step, and the estimate may jump"
                + ("; after a stop this long, reset() starts afresh"
                   if offset >= RESET_HINT_S else "")
                + (SECONDS_NOTE if spacing >= MS_HINT_S else ""))

    def _rate_text(self) -> str:
        stamps = [t for t, *_ in self.run]
        offs = [o for _, o, *_ in self.run]
        apart = [a for *_, a, _ in self.run]
        lo, hi = min(offs), max(offs)
        late = (f"about {_fixed(lo, 3)} s" if hi - lo < 5e-4
                else f"{_fixed(lo, 3)}-{_fixed(hi, 3)} s")
        head = (f"the frames miss the network's {self.step:g} s steps: the keyframes at "
                f"{', '.join(f'{t:g}' for t in stamps)} s came {late} late (past the "
                f"{self.tolerance:g} s tolerance)")
        s_lo, s_hi, total, n = self.spread
        if s_hi - s_lo > self.tolerance + EPS:  # the timestamps jitter
            return (head + f", their frames {s_lo:.3g} to {s_hi:.3g} s apart: timestamps "
                    "that jitter by more than the tolerance put keyframes off their steps, so "
                    "some steps the network takes are up to "
                    f"{_fixed(100 * (max(apart) / self.step - 1), 0)} % long and so are its "
                    "speeds; stamp each frame when it is captured (not when it arrives), at a "
                    "steady 25 Hz or more or a multiple of 2.5 Hz")
        mean, frames = sum(apart) / len(apart), total / n
        return (head + f", their frames {frames:.3g} s apart ({1 / frames:.3g} Hz), so every "
                f"step the network takes is {_fixed(100 * (mean / self.step - 1), 0)} % long "
                "and so are its speeds; give frames at 25 Hz or more, or at a multiple of "
                "2.5 Hz (a file at this rate is refused)"
                + (SECONDS_NOTE if frames >= MS_HINT_S else ""))


_NONE = (float("inf"), float("-inf"), 0.0, 0)  # the (min, max, sum, count) of no spacings


def _joined(a: tuple, b: tuple) -> tuple:
    """The ``(min, max, sum, count)`` of two sets of spacings."""
    return min(a[0], b[0]), max(a[1], b[1]), a[2] + b[2], a[3] + b[3]


def _fixed(x: float, places: int) -> str:
    """``x`` with ``places`` decimals below 10^4, else 3 significant digits (a stamp of 1e308
    makes no 300-digit offset)."""
    return f"{x:.{places}f}" if abs(x) < 1e4 else f"{x:.3g}"
