"""Live use: one frame of boxes in, one estimate out (:class:`OnlineEstimator`).

A robot or a phone has the boxes of the frame that just arrived, not a ``sequence.npz``::

    from hybrid_vb import OnlineEstimator

    est = OnlineEstimator(intrinsics=K, image_size=(1280, 720), camera_height=1.6)
    for boxes, stamp in camera_frames():  # boxes: {track id: [u_min, v_min, u_max, v_max]}
        e = est.update(boxes, stamp)
        e.camera, e.positions  # [x, y, yaw] and {track id: [x, y]}, first-camera frame

Each call runs one step of the same online core that ``python -m hybrid_vb.smooth`` runs over a
file (:mod:`hybrid_vb.online`; the file path feeds its frames through this class), so a
sequence fed frame by frame gives the file's result. The frame-rate rule is the file's, made
causal (:mod:`hybrid_vb.clock`): frames between the network's 0.4 s steps are not estimated
but propagated (``FrameEstimate.keyframe`` says which). Neither the work per frame nor the
memory grows with the stream's length: the window, the last two keyframes' estimates and,
per track id seen (for at most the last 10,000 ids retired, ``track_slots.MAX_RETIRED``),
about 3.5 kB for a track seen up to 30 frames (its packed row and its height and box-shape
samples, at most 500 each for a track seen longer; ``python scripts/stream_memory.py
--keyframes 600``: 3.49 kB per new id) are kept; the slots of tracks nothing holds any more
are given back (:mod:`hybrid_vb.slot_retire`), so a tracker that hands out new ids for hours
costs what the tracks in view cost (and an id that comes back meets its old state). The
estimates returned are copies: the caller may change them.
"""

from __future__ import annotations

import numbers
import warnings
from collections.abc import Mapping

import numpy as np

from .clock import GAP_WARN_S as GAP_WARN_S  # re-exported: the warnings' docs
from .clock import MS_HINT_S as MS_HINT_S
from .clock import RATE_WARN_STEPS as RATE_WARN_STEPS
from .clock import SECONDS_NOTE as SECONDS_NOTE
from .clock import KeyframeClock, LateKeyframes
from .errors import HybridVBError
from .records import FrameRecord
from .stream_checks import MAX_ODOMETRY_SPEED as MAX_ODOMETRY_SPEED  # re-exported: the docs
from .stream_checks import MAX_YAW_RATE as MAX_YAW_RATE
from .stream_checks import NO_FULL_READING_STEPS as NO_FULL_READING_STEPS
from .stream_checks import UNUSABLE_KEYFRAMES as UNUSABLE_KEYFRAMES
from .stream_checks import StreamCameraWarning as StreamCameraWarning
from .stream_checks import StreamCopyError as StreamCopyError
from .stream_checks import StreamOdometryWarning as StreamOdometryWarning
from .stream_checks import StreamWatch, gate_reading, refuse_copy, warn_principal_point
from .stream_estimates import FrameEstimate as FrameEstimate  # re-exported: the public name
from .stream_estimates import copy_estimate, keyframe_estimate, propagated
from .stream_ids import JumpedIds
from .stream_inputs import (  # noqa: F401 (StreamInputError, _compose: re-exported)
    StreamInputError,
    _camera_args,
    _compose,
    _level_pinhole,
    _parse_attitude,
    _parse_boxes,
    _parse_odometry,
    _timestamp,
    _warn_uncalibrated,
)


class StreamGapWarning(UserWarning):
    """A keyframe came :data:`GAP_WARN_S` or more after its step was due (frames missing
    from the stream): the network takes the whole gap as one 0.4 s step, so the estimate
    may jump. Given for each gap, but not for gaps that go on at a steady spacing (a stream
    slower than 2.5 Hz, or stamped in milliseconds): those are one :class:`StreamRateWarning`.
    A gap after :data:`MS_HINT_S` or more without a frame adds :data:`SECONDS_NOTE`. Silence
    it with ``warnings.simplefilter("ignore", StreamGapWarning)``."""


class StreamRateWarning(UserWarning):
    """The stream's frames miss the network's 0.4 s steps: :data:`RATE_WARN_STEPS` keyframes
    in a row came past the 0.02 s tolerance (gaps at a steady spacing among them), so each
    step the network takes is longer than 0.4 s and the speeds it sees are off by as much (a
    file at that rate is refused: FORMAT.md's frame-rate rule), or the timestamps jitter by
    more than the tolerance (frame spacings further apart than it: the advice is then to
    stamp frames at capture); frames :data:`MS_HINT_S` or more apart add
    :data:`SECONDS_NOTE`. Given once per estimator (and again after
    ``reset``); :class:`~hybrid_vb.clock.LateKeyframes` has the rules."""



def _flag(v, name: str) -> bool:
    if not isinstance(v, (bool, np.bool_)):
        raise StreamInputError(f"{name} must be True or False, got {v!r}")
    return bool(v)


class OnlineEstimator:
    """The online hybrid estimator for a live stream of boxes.

    ``intrinsics`` (3, 3) pinhole matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (px;
    FORMAT.md; another form is refused), ``image_size`` ``(width, height)`` (px),
    ``camera_height`` (m, the optical centre above the ground; the optical axis level),
    ``pedestrian_height`` (m, assumed); ``checkpoint``: a trained model's path (a ``str`` or
    ``pathlib.Path``; default: the shipped one); ``refine``: network + smoother (True) or the
    network alone (False); ``window``: frames in
    the smoother's window (default: the checkpoint's). ``wheel_odometry``: you will pass full
    ``[dx, dy, dyaw]`` odometry readings, so the smoother leans on them for scale as the file
    path does for a file with them (a gyroscope's yaw alone, or none: False; full readings given
    with False are warned of once, :class:`StreamOdometryWarning`). ``pitch``: the
    camera's optical axis this many radians below the horizontal (negative: above; at most 30
    deg), ``roll`` its rotation about that axis (positive: the image's right side lower):
    each frame's boxes are moved to the level camera first (:mod:`hybrid_vb.level`); a frame's
    own ``attitude`` (an IMU's) replaces them for that frame. ``distortion``: the lens's
    ``[k1, k2, p1, p2, k3]`` (OpenCV's model), undone before that (:mod:`hybrid_vb.undistort`,
    4.8-11.7 ms a frame of 5-30 boxes, median, one thread: results/bench_inputs.md, written
    by ``python -m hybrid_vb.bench --only-inputs --out results``). ``estimator``: a
    loaded :class:`hybrid_vb.smooth.Estimator` to share (then no ``checkpoint`` or
    ``window``). ``jump_gate``: a track id whose feet jump where no walk takes them is a new
    track from then on (:mod:`hybrid_vb.id_jumps`; default: the estimator's, off). The flags
    (``refine``, ``wheel_odometry``, ``jump_gate``) must be True or False; a bad flag,
    ``checkpoint`` or ``estimator`` is refused with a :class:`StreamInputError` naming it.

    Loading a checkpoint sets torch to one thread (``torch.set_num_threads(1)``), as the file
    path does: the network is small and the timings are those of one core. It cannot be
    pickled or copied (:class:`StreamCopyError`); its warnings: :mod:`hybrid_vb.stream_checks`.
    """

    _file = False  # a file's feed (_FileFeed): the file's own rules judged its inputs
    __reduce__ = refuse_copy  # its GTSAM graph holds Python callbacks

    def __init__(self, intrinsics, image_size, camera_height, pedestrian_height=1.7,
                 checkpoint=None, refine: bool = True, window: int | None = None, *,
                 wheel_odometry: bool = False, pitch: float = 0.0, roll: float = 0.0,
                 distortion=None, estimator=None, jump_gate: bool | None = None):
        import os

        from .estimator import Estimator
        from .track_heights import Camera

        refine = _flag(refine, "refine")
        wheel_odometry = _flag(wheel_odometry, "wheel_odometry")
        if checkpoint is not None and not isinstance(checkpoint, (str, os.PathLike)):
            raise StreamInputError(f"checkpoint must be a path (str or pathlib.Path) or None, "
                                   f"got {type(checkpoint).__name__}")
        if estimator is not None and not isinstance(estimator, Estimator):
            raise StreamInputError(f"estimator must be a loaded hybrid_vb.Estimator or None, "
                                   f"got {type(estimator).__name__}")
        self.camera = Camera(*_camera_args(intrinsics, image_size, camera_height,
                                           pedestrian_height))
        warn_principal_point(self.camera, quiet=self._file)
        self.attitude = _parse_attitude((pitch, roll), ("pitch", "roll"))
        self.distortion = None
        if distortion is not None:
            from .undistort import check_distortion

            try:
                self.distortion = check_distortion(distortion)
            except ValueError as exc:
                raise StreamInputError(str(exc)) from None
        if estimator is None:
            if window is not None and (isinstance(window, bool) or not isinstance(
                    window, numbers.Integral) or window < 2):
                raise StreamInputError(f"window must be a whole number of steps >= 2, got "
                                       f"{window!r}")
            try:
                estimator = Estimator(checkpoint, None if window is None else int(window))
            except HybridVBError as exc:  # an unreadable checkpoint: one line, a ValueError
                raise StreamInputError(str(exc).replace("--checkpoint ", "checkpoint ")) \
                    from None
            if refine:
                _warn_uncalibrated(estimator)
        elif checkpoint is not None or window is not None:
            raise StreamInputError("give either a loaded estimator or checkpoint / window")
        if estimator.train_cfg.smooth_states:
            raise StreamInputError(f"{estimator.path}: this model reads Kalman-smoothed box "
                                   "tracks, which need the whole sequence; a stream needs a "
                                   "model trained on raw boxes")
        self.estimator = estimator
        self.refine = refine
        self.wheel_odometry = wheel_odometry
        self.jump_gate = estimator.jump_gate if jump_gate is None else _flag(jump_gate,
                                                                             "jump_gate")
        self._smoothed = "off"  # the file path's fixed-lag reads (feed.py)
        self._retire = True  # give back the slots of tracks nothing holds (slot_retire)
        self._moved = False  # a file whose boxes import-mot moved (_for_file)
        self.reset()

    @classmethod
    def _for_file(cls, estimator, seq, refine: bool, smoothed: str, wheel_odometry: bool):
        """The file path's estimator for ``seq`` (its camera; the fixed-lag reads ``smoothed``
        = "values" / "covariances" kept in the records)."""
        est = _FileFeed(seq.intrinsics, seq.image_size, seq.camera_height,
                        seq.pedestrian_height, refine=refine, wheel_odometry=wheel_odometry,
                        estimator=estimator)
        est._smoothed = smoothed
        est._retire = False  # slot = column of the file (_columns): never renumbered
        # boxes import-mot undistorted or levelled: the outside clause was judged on the raw
        # ones (hybrid_vb.inputs.boxes_moved); the moved ones may lie beyond the frame
        from .inputs import boxes_moved

        est._moved = boxes_moved(seq)
        est.reset()
        return est

    def reset(self) -> None:
        """Start over: the next frame is the first (camera at the origin)."""
        from .online import OnlineCore

        self._core = OnlineCore(self.estimator.model, self.camera, self.estimator.smoother_cfg,
                                refine=self.refine, smoothed=self._smoothed,
                                full_odometry=self.wheel_odometry,
                                batch_speed_prior=self.estimator.batch_speed_prior)
        self._ids: dict[int, int] = {}  # slot -> track id
        self._jumps = JumpedIds(self.camera, self.jump_gate)  # ids given to someone else
        self._clock = KeyframeClock()
        self._late = LateKeyframes(self._clock.tolerance)  # what the warnings say
        self._odometry: list = []  # readings since the last keyframe
        self._watch = StreamWatch(self.camera, self.wheel_odometry, enabled=not self._file)
        self._keys: list[tuple[float, FrameEstimate]] = []  # the last two keyframes
        self.last_record: FrameRecord | None = None  # the core's record of the last keyframe

    # ------------------------------------------------------------------ the call
    def update(self, boxes: Mapping, timestamp: float, odometry=None,
               attitude=None, *, _cut=None) -> FrameEstimate:
        """The estimate after the frame at ``timestamp`` (s).

        ``boxes``: track id (int) -> ``[u_min, v_min, u_max, v_max]`` (px) of each track seen
        on this frame (any ids; new ones appear, old ones vanish; a track may come back).
        ``odometry``: ``(reading, sigma)`` of the step since the previous frame (FORMAT.md:
        ``[dx, dy, dyaw]`` in the previous camera's ground frame, NaN ``dx, dy`` for a
        gyroscope's yaw alone, all NaN for none; ``sigma`` (3,) > 0), or None. The readings
        of the frames between two keyframes are composed on SE(2) (only the yaws, summed,
        where a frame of the span reads no translation; none where a frame has no yaw) and
        their sigmas added in quadrature (``sigma * sqrt(frames)`` for a constant one), as the
        file path does. The reading given with the first frame is ignored; one implausibly fast
        (:data:`MAX_ODOMETRY_SPEED`, :data:`MAX_YAW_RATE`) is taken as all NaN, the first
        such warned of (:class:`StreamOdometryWarning`, once per estimator). Given an
        ``estimator=Estimator(odometry_ramps="scaled")`` (as ``smooth --odometry-ramps
        scaled``) the sigma also scales the covariances' odometry drift ramps (the
        position's by the first full reading's, the yaw's by each keyframe step's:
        ``SmootherConfig.odometry_ramp_ratio``). ``attitude``: ``(pitch, roll)`` (rad) of the
        camera at this frame, e.g. from an IMU, instead of the constructor's.

        Keyframes (:mod:`hybrid_vb.clock` has the rules in full): the first frame starts the
        clock, step k is due ``0.4 k`` s later; a frame within 0.02 s of the due time is the
        step's keyframe unless the next frame, one frame spacing later, would be nearer (then
        that one is); an earlier frame is none, unless the stream is sparse (this frame 0.2 s
        or more after the last), it is at most 0.08 s early and the next frame would be
        further off; a frame past the tolerance (the step's frame was dropped) is taken late,
        and the clock starts again from it only where it is more than 0.08 s late (less, the
        due times stay: at 25 fps without frame 10 the keyframes are 0.44 s, then 0.8 s).
        Other frames are not estimated: their estimate is the last keyframe's propagated
        (``keyframe=False``).

        Raises :class:`StreamInputError` (a ``ValueError``) naming the track id for an id that
        is no signed 64-bit integer or a box that is not 4 finite numbers with ``u_max >
        u_min`` and ``v_max > v_min``, and naming the argument for a timestamp that is not a
        number after the previous one, a malformed odometry or attitude (strings and bools are
        no numbers: ``"1.0"``, ``True`` are refused, though numpy would convert them); the
        estimator is then left exactly as it was. Boxes no camera could see (FORMAT.md,
        unusable boxes) are not an error: they are dropped (``FrameEstimate.dropped``).

        Its warnings (:class:`StreamGapWarning`, :class:`StreamRateWarning`,
        :mod:`hybrid_vb.stream_checks`) are given after the frame is taken in full: one turned
        into an error (``warnings.simplefilter("error", ...)``, ``pytest -W error``) raises
        from a complete update, so the estimator goes on as if the warning had been ignored
        (the frame is taken, and giving it again is refused as not after itself); only this
        frame's estimate is lost to the caller (``last_record`` holds the core's record of a
        keyframe).
        """
        stamp = _timestamp(timestamp, self._clock.last)
        parsed = _parse_boxes(boxes)
        pitch, roll = (self.attitude if attitude is None
                       else _parse_attitude(attitude, ("attitude pitch", "attitude roll")))
        parsed, dropped, cut = _level_pinhole(parsed, self.camera, pitch, roll,
                                              self.distortion,
                                              self.estimator.centre_rule("rollout"),
                                              self._moved)
        cut = cut if _cut is None else _cut  # the file path's, judged at its import
        odo, odo_notes = gate_reading(_parse_odometry(odometry), stamp, self._clock.last)
        # everything is checked: from here on the call changes the estimator
        usable = {i: b for i, b in parsed.items() if i not in dropped}
        last = self._clock.last
        first = last is None
        tick = self._clock.decide(stamp)
        core = self._core
        slots, cut_slots = {}, None if cut is None else set()
        if tick.keyframe:
            if self._retire:  # slots of tracks nothing holds any more go back
                remap = core.retire_dead()
                if remap is not None:
                    self._ids = {remap[n]: i for n, i in self._ids.items() if n in remap}
                    self._jumps.renumber(remap)
            self._jumps.judge(stamp, usable, cut, core.tracks.slots, core.t)
            for i in sorted(usable):
                n = core.slot(self._jumps.key(i))
                self._ids[n] = i
                slots[n] = usable[i]
                if cut is not None and i in cut:
                    cut_slots.add(n)
        self._clock.commit(stamp, tick)
        said = None if first else self._late.see(stamp, tick, stamp - last)
        notes = _late_notes(said) + self._watch.readings(odo_notes)
        if not first:
            self._odometry.append(odo)
        if not tick.keyframe:
            self.last_record = None
            out = propagated(self._keys, stamp, dropped)
        else:
            reading = _compose(self._odometry)
            self._odometry = []
            rec = core.step(slots, reading, cut=cut_slots)
            notes += self._watch.keyframe(stamp, len(parsed), len(usable), reading, first)
            self.last_record = rec
            est = keyframe_estimate(rec, self._ids, self._jumps.live, stamp, tick.offset,
                                    dropped)
            self._keys = (self._keys + [(stamp, est)])[-2:]
            out = copy_estimate(est)  # the caller's to change: propagation reads the kept one
        # warned last, the update complete: a warning raised as an error loses the caller
        # this frame's estimate, not the estimator its state
        _say(notes)
        return out

    def _finish(self):
        """The window's fixed-lag reads of the frames still in it (the end of a file)."""
        return self._core.finish()

    def _columns(self, track_ids):
        """``columns(t)``: slot -> column of a file's ``track_ids`` (:meth:`JumpedIds.columns`)."""
        col = {int(i): c for c, i in enumerate(track_ids)}
        return self._jumps.columns({n: col[i] for n, i in self._ids.items()})


class _FileFeed(OnlineEstimator):
    """The file path's estimator (:meth:`OnlineEstimator._for_file`): the file decided its
    ``wheel_odometry`` from all its readings and its rules judged its camera and boxes
    (:mod:`hybrid_vb.inputs`), so the stream's warnings of them are off."""

    _file = True


# ---------------------------------------------------------------------- argument checks
def _late_notes(said) -> list[tuple[type, str]]:
    """The clock's ``(kind, message)`` of a late keyframe (:class:`~hybrid_vb.clock.
    LateKeyframes`; None: none) as ``[(warning class, message)]``."""
    if said is None:
        return []
    kind, message = said
    return [(StreamGapWarning if kind == "gap" else StreamRateWarning, message)]


def _say(notes) -> None:
    """Warn each ``(warning class, message)`` of ``notes``, at the line that called
    :meth:`OnlineEstimator.update`."""
    for kind, message in notes:
        warnings.warn(message, kind, stacklevel=3)
