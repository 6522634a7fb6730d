"""A box the image's bottom border cut, made whole again: what the network and the
reprojection factors read of a person standing close to the camera.

A detector or tracker reports a person whose feet are below the frame with a box cut at the
bottom row; the renderer the network was trained on draws the whole box, past the border
(12 % of val boxes on 16 random cameras reach past the bottom). Fed the cut box, the network
reads a short person far away: on val (272 files of 32 random cameras, noisy, rollout, the
batch) boxes clipped to the image raise the camera's error from 1.18 to 1.32 m.
:class:`TrackAspects` keeps
each track's box shape (height over width) from its boxes that no border cut, and
:meth:`TrackAspects.whole` extends a cut box's bottom to ``v_min + aspect * width``; the box
stays flagged as cut, so it gives no height sample and its bottom is read as no foot
(``smoother.clipped_bottom``). Back to 1.20 m on that val, and on a held-out draw (250 files)
2.14 -> 1.76 m (docs/RESULTS.md, "A box the bottom border cut, made whole").
"""

from __future__ import annotations

from collections import deque

import numpy as np

#: the box width (m) the renderer draws every person with (``data.render.RenderConfig``): the
#: assumed shape of a track before one of its boxes is seen whole
PEDESTRIAN_WIDTH = 0.5
#: px: a box edge this close to the image's left, right or top border may be cut there
BORDER_PX = 1.0
MAX_ASPECT_SAMPLES = 500  # boxes per track the shape median keeps (as TrackHeights' heights)


class TrackAspects:
    """Per-track box shape ``(v_max - v_min) / (u_max - u_min)`` (px / px), the median over
    the track's last :data:`MAX_ASPECT_SAMPLES` boxes that touch no border (for a person of
    height ``h`` and width ``w`` it is ``fy h / (fx w)`` at every depth); before one, the
    assumed person's, ``fy pedestrian_height / (fx PEDESTRIAN_WIDTH)``. ``camera``: a
    :class:`~hybrid_vb.track_heights.Camera` or a sequence."""

    def __init__(self, camera):
        K = np.asarray(camera.intrinsics, dtype=np.float64)
        self.default = float(K[1, 1] / K[0, 0] * camera.pedestrian_height / PEDESTRIAN_WIDTH)
        self.width = float(camera.image_size[0])
        self.samples: dict[int, deque[float]] = {}

    def observe(self, n: int, box) -> None:
        """A box of track ``n`` that the bottom border did not cut (pixels); kept where it
        touches no other border either."""
        u0, v0, u1, v1 = (float(x) for x in box)
        if u1 - u0 <= 0 or u0 <= BORDER_PX or u1 >= self.width - BORDER_PX or v0 <= BORDER_PX:
            return
        s = self.samples.get(n)
        if s is None:
            s = self.samples[n] = deque(maxlen=MAX_ASPECT_SAMPLES)
        s.append((v1 - v0) / (u1 - u0))

    def aspect(self, n: int) -> float:
        s = self.samples.get(n)
        return float(np.median(s)) if s else self.default

    def whole(self, n: int, box) -> np.ndarray:
        """Track ``n``'s cut ``box`` with its bottom where the whole person's would be:
        ``max(v_max, v_min + aspect * (u_max - u_min))`` (never above the cut)."""
        out = np.array(box, dtype=np.float64)
        out[3] = max(out[3], out[1] + self.aspect(n) * (out[2] - out[0]))
        return out

    def border_cuts(self, box) -> tuple[bool, bool, bool]:
        """Whether the image's left, right or top border may have cut ``box`` (px): that edge
        within :data:`BORDER_PX` of it (a box reaching past a border was drawn whole)."""
        u0, v0, u1, _ = (float(x) for x in box)
        return (abs(u0) <= BORDER_PX, abs(u1 - self.width) <= BORDER_PX, abs(v0) <= BORDER_PX)

    def mend_sides(self, n: int, box) -> np.ndarray:
        """Track ``n``'s ``box`` (not cut at the bottom) made whole where one border cut it: a
        top cut (and neither side) moves its top to ``v_max - aspect * width``; a left or right
        cut (not both, and not the top) widens it on that side to ``height / aspect``; never
        smaller than ``box``; any other box as it is."""
        out = np.array(box, dtype=np.float64)
        left, right, top = self.border_cuts(out)
        a = self.aspect(n)
        if top and not (left or right):
            out[1] = min(out[1], out[3] - a * (out[2] - out[0]))
        elif left != right and not top:
            w = (out[3] - out[1]) / a
            if left:
                out[0] = min(out[0], out[2] - w)
            else:
                out[2] = max(out[2], out[0] + w)
        return out

    def forget(self, n: int) -> None:
        self.samples.pop(n, None)


#: probe (session 31): also make whole a box the left, right or top border cut
#: (:meth:`TrackAspects.mend_sides`); off
MEND_SIDES = False


def whole_boxes(aspects: TrackAspects, node: dict[int, int], boxes: dict, cut: set | None,
                image_height: float) -> tuple[dict, set]:
    """One frame's ``boxes`` (by slot; ``node``: slot -> the track's node, which ``aspects``
    is keyed by) with each cut one made whole by its track's shape, which the others update;
    and the cut slots (``cut``, or those :func:`~hybrid_vb.smoother.clipped_bottom` says
    against ``image_height``)."""
    from .smoother import clipped_bottom

    if cut is None:
        cut = {n for n, b in boxes.items() if clipped_bottom(b, image_height)}
    out = {}
    for n, b in boxes.items():
        if n in cut:
            out[n] = aspects.whole(node[n], b)
        else:
            aspects.observe(node[n], b)
            out[n] = aspects.mend_sides(node[n], b) if MEND_SIDES else b
    return out, cut


def cut_columns(seq) -> list[set[int] | None]:
    """Per frame of ``seq``, the columns whose box the image's bottom border cut as
    ``import-mot`` judged them before moving the boxes (its ``bottom_cut`` extra); None on
    every frame of a file without it (each box is then judged against the image height)."""
    mask = seq.extras.get("bottom_cut")
    if mask is None:
        return [None] * seq.T
    return [{int(n) for n in np.flatnonzero(row)} for row in np.asarray(mask, dtype=bool)]


def whole_sequence(seq):
    """``seq`` (a :class:`~hybrid_vb.sequence.Sequence`) with every box the bottom border cut
    made whole as the stream makes it (:func:`whole_boxes` frame by frame in time order, each
    track's shape from its own earlier uncut boxes), for the paths that read a sequence as a
    whole: the one-step protocol and the network-alone batched rollouts
    (:func:`hybrid_vb.model.rollout.rollout_sequences`). The cut is kept in the
    ``bottom_cut`` extra ``(T, N)`` bool, so that such a box still gives no foot and no
    height sample. ``seq`` itself (the same object) where no box is cut; boxes in px."""
    from dataclasses import replace

    cols = cut_columns(seq)
    aspects = TrackAspects(seq)
    height = float(seq.image_size[1])
    boxes = np.array(seq.boxes, dtype=np.float64)
    mask = np.zeros(boxes.shape[:2], dtype=bool)
    ident = range(seq.N)
    for t in range(seq.T):
        obs = np.flatnonzero(seq.observed[t])
        out, cut = whole_boxes(aspects, ident, {int(n): boxes[t, n] for n in obs}, cols[t],
                               height)
        for n in obs:
            boxes[t, n] = out[int(n)]
        mask[t, list(cut)] = True
    if (not mask.any() and "bottom_cut" not in seq.extras
            and np.array_equal(boxes, seq.boxes, equal_nan=True)):
        return seq
    return replace(seq, boxes=boxes, extras={**seq.extras, "bottom_cut": mask})
