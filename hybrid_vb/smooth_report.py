"""What ``python -m hybrid_vb.smooth`` (:mod:`hybrid_vb.smooth`) counts while it runs and prints
at the end: each estimate's error terms against the ground truth (refine-off, dead reckoning,
the hybrid without odometry, refine-on), its time per frame, the frames the smoother fell back
on and the boxes the input rule dropped (:class:`Tally`), and the warnings a written result
carries (:func:`result_warnings`)."""

from __future__ import annotations

import sys
import textwrap
from dataclasses import dataclass, field

import numpy as np

from .smooth_jobs import results_table

#: the printed table's rows, in order (those with no sequence are left out)
ROWS = ("refine-off", "odometry alone", "refine-on, no odometry", "refine-on")


@dataclass
class Tally:
    """The run's running totals. ``protocol``: the run's (``rollout`` / ``one-step``);
    ``refine``: whether the smoother ran (refine-on rows and fallback counts)."""

    protocol: str
    refine: bool
    terms: dict[str, list] = field(default_factory=lambda: {k: [] for k in ROWS})
    times: dict[str, list] = field(
        default_factory=lambda: {"refine-off": [0.0, 0], "refine-on": [0.0, 0]})
    written: int = 0
    total_frames: int = 0
    failed_frames: int = 0
    dropped: int = 0
    unread_odometry: int = 0  # one-step sequences whose file has readings (none are used)

    def add_terms(self, seq, res) -> None:
        """Add one sequence's error terms (:func:`~hybrid_vb.metrics.error_terms`) of every
        estimate its result holds; nothing without ground truth."""
        from .metrics import error_terms

        if not seq.has_ground_truth:
            return
        p = self.protocol
        self.terms["refine-off"].append(error_terms(seq, res.raw_camera, res.raw_positions, p,
                                                    res.extras.get("raw_positions_cov"),
                                                    res.extras.get("raw_camera_cov")))
        if self.refine:
            self.terms["refine-on"].append(error_terms(seq, res.camera, res.positions, p,
                                                       res.positions_cov, res.camera_cov))
        ex = res.extras
        if p == "one-step":  # no reading enters (a result written before said otherwise)
            self.unread_odometry += seq.odometry is not None
            return
        if "odometry_camera" in ex and np.isfinite(ex["odometry_camera"]).all():
            self.terms["odometry alone"].append(error_terms(
                seq, ex["odometry_camera"], ex["odometry_positions"], p))
        if "no_odometry_camera" in ex:
            self.terms["refine-on, no odometry"].append(error_terms(
                seq, ex["no_odometry_camera"], ex["no_odometry_positions"], p,
                ex["no_odometry_positions_cov"], ex.get("no_odometry_camera_cov")))

    def add_run(self, res, n_key: int, t_raw: float, t_ref: float) -> None:
        """Count one written result of ``n_key`` estimated frames: its fallbacks, its dropped
        boxes and its seconds (network alone ``t_raw``, the smoother's extra ``t_ref``)."""
        self.written += 1
        self.add_counts(res, n_key)
        for name, secs in (("refine-off", t_raw), ("refine-on", t_raw + t_ref)):
            self.times[name][0] += secs
            self.times[name][1] += n_key

    def add_counts(self, res, n_key: int | None = None) -> None:
        """Count one result's estimated frames (``n_key``; None: its ``keyframe`` mask's),
        the frames the smoother fell back on and its dropped boxes: a result written now
        (:meth:`add_run`) or earlier (``--skip-existing``), so the counts cover the table's
        sequences. A result without those extras adds nothing."""
        ex = res.extras
        key = ex.get("keyframe")
        if key is None:
            return
        key = np.asarray(key, dtype=bool)
        self.total_frames += int(key.sum()) if n_key is None else n_key
        if self.refine and "refine_failed" in ex:
            self.failed_frames += int(np.asarray(ex["refine_failed"])[key].sum())
        if "dropped_boxes" in ex:
            self.dropped += int(np.asarray(ex["dropped_boxes"]).sum())

    def rows(self) -> dict[str, dict]:
        """Each estimate's pooled metrics (:func:`~hybrid_vb.metrics.summarize`) and
        ``ms_per_frame`` (per estimated frame, the keyframes of a resampled file; NaN where
        not timed), for the estimates with any sequence."""
        from .metrics import summarize

        out = {}
        for name in ROWS:
            if self.terms[name]:
                m = summarize(self.terms[name])
                secs, frames = self.times.get(name, (0.0, 0))
                m["ms_per_frame"] = 1e3 * secs / frames if frames else float("nan")
                m["sequences"] = len(self.terms[name])
                out[name] = m
        return out

    def print_summary(self, rows: dict[str, dict], estimate: str, any_result: bool) -> None:
        """The table (with ground truth) or why there is none, then the fallback and
        dropped-box counts, on stdout."""
        if rows:
            n = len(self.terms["refine-off"])
            print(f"\n{self.protocol} protocol, {n} sequence{'s' if n > 1 else ''} with ground "
                  f"truth{' (pooled)' if n > 1 else ''}:")
            print(results_table(rows))
            print(textwrap.fill(SMOOTH_COLUMNS.format(protocol=PROTOCOL_NOTE[self.protocol]),
                                96, break_on_hyphens=False))
            if any(m.get("sequences", n) < n for m in rows.values()):
                print("a row over fewer sequences holds only the files with what it needs "
                      "(odometry: the files with readings); compare it with the others on "
                      "those files alone")
            if self.written < len(self.terms["refine-off"]) and self.written:
                print(f"ms / frame: the {self.written} sequence{'s' if self.written > 1 else ''}"
                      " run now (the others' results were reused: --skip-existing)")
            if estimate == "smoothed":
                print("refine-on: the fixed-lag smoothed estimate (each frame once the window "
                      "has moved past it)")
            elif estimate == "batch":
                print("refine-on: the batch estimate (the whole sequence in one graph)")
            if self.unread_odometry:
                print(ONE_STEP_ODOMETRY.format(n=self.unread_odometry,
                                               s="s" if self.unread_odometry > 1 else ""))
        elif any_result:
            print("no ground truth in the input: no accuracy printed")
        if self.refine and self.total_frames:
            print(f"refinement fell back to the network on {self.failed_frames} of "
                  f"{self.total_frames} frames")
        if self.dropped:
            print(f"dropped {self.dropped} unusable box{'es' if self.dropped > 1 else ''} "
                  "(FORMAT.md, unusable boxes)")


#: under a one-step table whose files have odometry (evaluate's refine table says the same)
ONE_STEP_ODOMETRY = ("one-step: the odometry readings of {n} file{s} are not used (each frame "
                     "starts from the true pose of the frame before): no odometry rows")

#: the legend under smooth's table (FORMAT.md, "Metrics"; score prints the longer one)
SMOOTH_COLUMNS = ("columns (m, rad): dx, the pedestrians' mean world position error; dx_rel, "
                  "the same seen from the previous frame's camera; dr, each step's turn error; "
                  "dt, the camera's position error; in95, the share of positions inside their "
                  "95 % ellipse (0.95 when honest); ms / frame, the time per estimated 0.4 s "
                  "frame (a keyframe: of a 25 fps file, one frame in 10); {protocol}")
PROTOCOL_NOTE = {"rollout": "rollout: each frame from the estimator's own previous estimate, "
                            "what a user gets",
                 "one-step": "one-step: each frame from the true previous state (the paper's "
                             "Table I)"}


def result_warnings(name: str, res) -> list[str]:
    """The lines a written result of input ``name`` warns with (on stderr, even with
    ``--quiet``): a batch solve not made, or a Gauss-Newton that did not settle."""
    out = []
    if bool(res.extras.get("batch_failed", False)):
        out.append(f"{name}: the batch solve was not made (a frame without a network "
                   "prediction, or the solve failed); the online estimate is written "
                   "(batch_failed); where the solve failed, --batch-solve guarded may make it")
    last = float(res.extras.get("batch_unsettled", np.nan))
    if np.isfinite(last):
        out.append(f"{name}: the batch's Gauss-Newton did not settle (its last step at the "
                   f"iteration cap moved a value by {last:.2g} m or rad; batch_unsettled): "
                   "try --batch-solve guarded, which converges; on 7 of 8 such val files it "
                   "held the people's relative geometry better, the world errors went either "
                   "way (docs/RESULTS.md, 'The batch's Gauss-Newton on a long standing walk')")
    return out


def warn(lines, write=None) -> None:
    """Print each line on stderr (through ``write``, e.g. a tqdm bar's, when given)."""
    for line in lines:
        if write is None:
            print(line, file=sys.stderr)
        else:
            write(line, file=sys.stderr)
