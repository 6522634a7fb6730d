"""What a restart's fresh window (``hybrid_vb.fallback.fresh_window``) does to the covariances
of the tracks relative to the camera. The shipped model's online hybrid runs a file up to frame
``--frame``; a fresh window is then anchored at that frame on the window's own estimate of it
(camera and track positions with their marginal covariances, as a restart anchors on the
estimate it keeps), and the two reads of the same frame are compared: each track's relative
std (``rel_cov``, in the camera's axes: forward, left) in the fresh window over the one in the
running window, the larger of the two axes per track, summarised over the frame's tracks; and
the same for the world position std and the camera's. The fresh window's priors are
independent (a pose prior and one prior per track), so the camera-track cross-covariance the
running window held is dropped: the world stds stay, the relative ones widen.

    python scripts/restart_rel_cov.py [examples/students_noisy.npz] [--frame 9]

The read-out scales of relative covariances (``rel_seen_scale``, ``rel_range_px``,
``rel_unseen_scale``) are set to none for both reads (covariances only; no estimate changes
with the shipped feedback "network"), so that the two are the graphs' own marginals: in the
fresh window no track has a box at the frame. Reads no ground truth; a few seconds.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from hybrid_vb.cut_boxes import cut_columns
from hybrid_vb.estimator import Estimator
from hybrid_vb.fallback import fresh_window
from hybrid_vb.hybrid import odometry_steps
from hybrid_vb.odometry import has_full_reading
from hybrid_vb.online import OnlineCore
from hybrid_vb.sequence import load_sequence


def _sd(c: np.ndarray) -> np.ndarray:
    return np.sqrt(np.diag(c))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("file", nargs="?", default="examples/students_noisy.npz")
    p.add_argument("--frame", type=int, default=9, help="the frame restarted (default 9)")
    a = p.parse_args(argv)
    est = Estimator()
    seq = load_sequence(a.file)
    if abs(float(seq.dt) - 0.4) > 1e-9:
        raise SystemExit(f"{a.file}: dt {seq.dt:g} s; this probe reads files at the network's "
                         "0.4 s step")
    if not 0 < a.frame < seq.T:
        raise SystemExit(f"--frame must lie in 1..{seq.T - 1}")
    cfg = replace(est.smoother_cfg, rel_seen_scale=1.0, rel_range_px=0.0,
                  rel_unseen_scale=1.0, odometry_rel_seen_scale=None,
                  odometry_rel_unseen_scale=None)
    odo = odometry_steps(seq)
    full = odo is not None and has_full_reading(seq.odometry)
    core = OnlineCore(est.model, seq, cfg, full_odometry=full)
    core.reserve(range(seq.N))
    cut = cut_columns(seq)
    for t in range(a.frame + 1):
        boxes = {int(n): seq.boxes[t, n] for n in np.flatnonzero(seq.observed[t])}
        rec = core.step(boxes, None if odo is None or t == 0 else odo[t], cut=cut[t])
        if rec.refine_failed:
            raise SystemExit(f"frame {t} fell back to the network: pick another --frame")
    sm = core.sm
    t = max(sm.tracks)
    before = sm.estimate(t)
    new, held = fresh_window(sm.cfg, core.camera, t, before.cam, before.cam_cov, before.pos,
                             before.pos_cov)
    after = new.estimate(t)
    tracks = [n for n in before.pos if n in held]
    rel = np.array([(_sd(after.rel_cov[n]) / _sd(before.rel_cov[n])).max() for n in tracks])
    world = np.array([(_sd(after.pos_cov[n]) / _sd(before.pos_cov[n])).max() for n in tracks])
    cam = _sd(after.cam_cov) / _sd(before.cam_cov)
    print(f"{a.file}, frame {t}, {len(tracks)} tracks; camera sd (x, y m, yaw rad) "
          f"{np.array2string(_sd(before.cam_cov), precision=3)}")
    print(f"relative sd, fresh window / running window: median {np.median(rel):.1f}x, "
          f"min {rel.min():.1f}x, max {rel.max():.1f}x")
    print(f"world position sd, the same: median {np.median(world):.3f}x, "
          f"max {world.max():.3f}x; camera sd {np.array2string(cam, precision=3)}x")


if __name__ == "__main__":
    main()
