"""``python -m hybrid_vb.evaluate``: Table I of the paper, for our models, beside its numbers.

``network`` table: TransMotion-I/-C, ViewBirdiformer-I/-C and the two ablations (refine-off),
on the intra / cross test parts, for each protocol and condition. ``refine`` table: refine-off
vs refine-on (the hybrid smoother: the online estimate and, for the rollout, the fixed-lag
smoothed one; ``smooth``'s default for a file, the batch, is not a row: score ``smooth FOLDER``
with ``python -m hybrid_vb.score``) on the intra test parts, with ViewBirdiformer-I trained on
the three scenes' intra train parts (``vb_i_all_noisy.pt``, the paper's model; ``--refine-model
shipped``: the model ``smooth`` uses, ``vb_r_all_noisy.pt``, that one fine-tuned on its own
rollouts; ``per-scene``: each scene's own). Every
number is computed here from rendered test data (never a held-out scene); markdown and JSON go
to ``--out``, with the command that made them and the time per frame on this machine.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

from . import parallel
from .cli_text import ArgumentParser, plain
from .data.eth_ucy import TRAIN_SCENES
from .data.render import RenderConfig, render_scene
from .errors import ConfigError, HybridVBError
from .metrics import error_terms, summarize
from .npzio import check_writable, json_text, missing_part, remove_if_empty, write_text_atomic

CK_DIR = Path(__file__).resolve().parent / "checkpoints"

# The paper's Table I and ablation table (one-step protocol, ideal boxes):
# {row: {scene: (dx_rel, dx, dr, dt)}}; None = not reported.
PAPER = {
    "TransMotion-I": {"hotel": (None, 0.183, None, None), "eth": (None, 0.201, None, None),
                      "students": (None, 0.216, None, None)},
    "TransMotion-C": {"hotel": (None, 0.106, None, None), "eth": (None, 0.223, None, None),
                      "students": (None, 0.211, None, None)},
    "ViewBirdiformer-I": {"hotel": (0.123, 0.123, 0.125, 0.085),
                          "eth": (0.170, 0.170, 0.032, 0.093),
                          "students": (0.071, 0.071, 0.061, 0.068)},
    "ViewBirdiformer-C": {"hotel": (0.097, 0.098, 0.063, 0.091),
                          "eth": (0.216, 0.217, 0.101, 0.098),
                          "students": (0.058, 0.059, 0.080, 0.069)},
    "w/o RelTransform": {"hotel": (2.115, None, 0.055, 0.277), "eth": (2.105, None, 0.053, 0.279),
                         "students": (1.713, None, 0.090, 0.269)},
    "w/o ReprojectionLoss": {"hotel": (0.148, None, 0.148, 0.197),
                             "eth": (0.180, None, 0.038, 0.179),
                             "students": (0.081, None, 0.065, 0.111)},
    "ViewBirdiformer-I w/ post-processing": {"hotel": (0.062, 0.081, 0.014, 0.059),
                                             "eth": (0.087, 0.102, 0.015, 0.091),
                                             "students": (0.010, 0.010, 0.002, 0.011)},
    "GeoVB-SF": {"hotel": (0.048, 0.052, 0.015, 0.062), "eth": (0.070, 0.079, 0.015, 0.089),
                 "students": (0.009, 0.010, 0.001, 0.009)},
}

# row name -> (checkpoint file pattern, split of the test data)
NETWORK_ROWS = {
    "TransMotion-I": ("tm_i_{scene}_noisy.pt", "intra"),
    "TransMotion-C": ("tm_c_{scene}_noisy.pt", "cross"),
    "ViewBirdiformer-I": ("vb_i_{scene}_noisy.pt", "intra"),
    "ViewBirdiformer-I, trained on ideal": ("vb_i_{scene}_ideal.pt", "intra"),
    "ViewBirdiformer-C": ("vb_c_{scene}_noisy.pt", "cross"),
    "w/o RelTransform": ("abl_norel_{scene}_noisy.pt", "intra"),
    "w/o ReprojectionLoss": ("abl_noreproj_{scene}_noisy.pt", "intra"),
    "ViewBirdiformer (default, all scenes)": ("vb_i_all_noisy.pt", "intra"),
}
METRICS = ("dx_rel", "dx", "dr", "dt")


def test_sequences(scene: str, split: str, condition: str, max_sequences: int | None):
    # every sequence, also those where nobody is ever in view (the camera is still estimated)
    seqs = list(render_scene(scene, split, "test", RenderConfig(condition=condition)))
    if max_sequences and len(seqs) > max_sequences:
        seqs = seqs[::len(seqs) // max_sequences][:max_sequences]
    return seqs


def evaluate_network(ck: Path, seqs, protocol: str) -> dict:
    """Refine-off metrics of one checkpoint on ``seqs`` (pooled), with ms per frame (timed
    after an untimed warm-up call on the first sequence)."""
    import torch

    from .model.checkpoint import load_checkpoint
    from .model.rollout import one_step, rollout_sequences

    torch.set_num_threads(1)
    model, tcfg, _, meta = load_checkpoint(ck, name="--checkpoints")
    if protocol == "rollout" and not getattr(model, "predicts_camera", True):
        return {"note": "n/a: TransMotion never sees the boxes, so it cannot run online"}
    run = one_step if protocol == "one-step" else rollout_sequences
    with torch.inference_mode():  # untimed: the first call's lazy imports (torch's padded
        run(model, seqs[:1], tcfg.smooth_states)  # attention path: 0.5 s) and allocations
    t0 = time.perf_counter()
    with torch.inference_mode():
        res = run(model, seqs, tcfg.smooth_states)
    el = time.perf_counter() - t0
    m = summarize([error_terms(s, r["camera"], r["positions"], protocol, r["positions_cov"])
                   for s, r in zip(seqs, res)])
    m["ms_per_frame"] = 1e3 * el / sum(s.T for s in seqs)
    m["train_minutes"] = meta.get("train_minutes")
    return m


SMOOTHED_ROW = "refine-on, smoothed"


ODOMETRY_ROWS = ("odometry alone", "refine-on, no odometry")


def _refine_task(est, task) -> dict:
    """One test sequence through the CLI's path: its error terms per row and seconds."""
    s, protocol = task
    terms, secs = {}, {}
    res, a, b = est.run(s, protocol, refine=True)
    secs["refine-off"], secs["refine-on"] = a, a + b
    failed = int(res.extras["refine_failed"].sum())
    terms["refine-off"] = error_terms(s, res.raw_camera, res.raw_positions, protocol,
                                      res.extras["raw_positions_cov"])
    terms["refine-on"] = error_terms(s, res.camera, res.positions, protocol, res.positions_cov)
    ex = res.extras
    if "odometry_camera" in ex and np.isfinite(ex["odometry_camera"]).all():
        terms[ODOMETRY_ROWS[0]] = error_terms(s, ex["odometry_camera"], ex["odometry_positions"],
                                              protocol)
    if "no_odometry_camera" in ex:
        terms[ODOMETRY_ROWS[1]] = error_terms(s, ex["no_odometry_camera"],
                                              ex["no_odometry_positions"], protocol,
                                              ex["no_odometry_positions_cov"])
    if protocol == "rollout" and s.odometry is None:
        res, a, b = est.run(s, protocol, refine=True, estimate="smoothed")
        secs[SMOOTHED_ROW] = a + b
        terms[SMOOTHED_ROW] = error_terms(s, res.camera, res.positions, protocol,
                                          res.positions_cov)
    return {"terms": terms, "secs": secs, "failed": failed}


def evaluate_refine(ck: Path, seqs, protocol: str, backend=None) -> dict:
    """Refine-off and refine-on metrics (pooled) with ms per frame, through the CLI's path;
    for the rollout also the fixed-lag smoothed estimate (``smooth --estimate smoothed``, a
    run of its own so that each row's ms per frame is its own). Sequences with odometry add
    the rows of :data:`ODOMETRY_ROWS` (dead reckoning; the hybrid without the readings) under
    the rollout; the one-step protocol reads no odometry, and has no such rows.
    ``backend``: where the sequences run (:mod:`hybrid_vb.parallel`; None: this process);
    the metrics are the same whatever it is."""
    from . import parallel
    from .smooth import Estimator

    # workers get this one (forked or via Ray); a bad file is one of --checkpoints'
    est = Estimator(ck, compare_odometry=True, name="--checkpoints")
    terms = {"refine-off": [], "refine-on": [], SMOOTHED_ROW: [], ODOMETRY_ROWS[0]: [],
             ODOMETRY_ROWS[1]: []}
    secs = dict.fromkeys(terms, 0.0)
    failed = 0
    for i, r in parallel.run(_refine_task, [(s, protocol) for s in seqs], backend,
                             setup=parallel.given, setup_args=(est,), ordered=True):
        if isinstance(r, parallel.TaskFailure):
            raise HybridVBError(f"{ck.name}: test sequence {i}: {r.message}")
        failed += r["failed"]
        for k, v in r["terms"].items():
            terms[k].append(v)
        for k, v in r["secs"].items():
            secs[k] += v
    frames = sum(s.T for s in seqs)
    out = {}
    for k, v in terms.items():
        if v:
            out[k] = summarize(v)
            out[k]["ms_per_frame"] = (float("nan") if k in ODOMETRY_ROWS
                                      else 1e3 * secs[k] / frames)
    out["refine-on"]["refine_failed_frames"] = failed
    return out


def _fmt(v) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{v:.3f}"


#: what every table's columns are (FORMAT.md, Metrics), written under the command line
LEGEND = ("Columns (FORMAT.md, Metrics): dx, dx_rel, dt in metres, dr in radians, over each "
          "scene's test sequences; in95: the share of observed positions inside their 95 % "
          "region (0.95 for consistent covariances); ms/frame: the whole per-frame cost on one "
          "thread, averaged over the scenes.\n")


def _counts_line(rows: dict) -> str:
    """The sequences each scene's cells pool (``summarize``'s ``n_sequences``), for under a
    table: ``rows`` row -> scene -> metrics; a row that pooled fewer (dead reckoning leaves
    out a file without full readings) is named with its own counts."""
    def counts(by_scene: dict) -> dict:
        return {s: by_scene[s]["n_sequences"] for s in TRAIN_SCENES
                if "n_sequences" in by_scene.get(s, {})}

    per_row = {row: counts(by_scene) for row, by_scene in rows.items()}
    full: dict = {}
    for c in per_row.values():
        for s, n in c.items():
            full[s] = max(full.get(s, 0), n)
    if not full:
        return ""
    text = "Test sequences per scene: " + ", ".join(f"{s} {n}" for s, n in full.items())
    fewer = [f"{row}: " + ", ".join(f"{s} {n}" for s, n in c.items())
             for row, c in per_row.items() if c and c != full]
    return "\n\n" + text + (f" ({'; '.join(fewer)})" if fewer else "") + "."


def network_markdown(results: dict, protocol: str, condition: str) -> str:
    head = ["| model |"] + [f" {s} dx_rel | dx | dr | dt |" for s in TRAIN_SCENES]
    lines = ["".join(head) + " ms/frame |",
             "|---|" + "---:|" * (4 * len(TRAIN_SCENES) + 1)]
    for row in NETWORK_ROWS:
        cells, ms = [], []
        for scene in TRAIN_SCENES:
            m = results.get(row, {}).get(scene)
            if m is None or "note" in m:
                cells += ["n/a"] * 4
                continue
            cells += [_fmt(m.get(k)) for k in METRICS]
            ms.append(m["ms_per_frame"])
        lines.append(f"| {row} | " + " | ".join(cells) + f" | {_fmt(np.mean(ms)) if ms else 'n/a'}"
                     " |")
        if protocol == "one-step" and condition == "ideal" and row in PAPER:
            p = [_fmt(x) for scene in TRAIN_SCENES for x in PAPER[row][scene]]
            lines.append(f"| *paper: {row}* | " + " | ".join(p) + " | |")
    return "\n".join(lines) + _counts_line(results)


REFINE_DEFAULT = "vb_i_all_noisy.pt"
#: --refine-model shipped: the model ``smooth`` uses (hybrid_vb.estimator.DEFAULT_CHECKPOINT)
REFINE_SHIPPED = "vb_r_all_noisy.pt"
REFINE_LABEL = {"default": "ViewBirdiformer-I (default, all scenes)",
                "shipped": "ViewBirdiformer-I fine-tuned on its rollouts (shipped)",
                "per-scene": "ViewBirdiformer-I"}


def refine_markdown(results: dict, protocol: str, condition: str,
                    label: str = "ViewBirdiformer-I") -> str:
    lines = ["| estimate |" + "".join(f" {s} dx_rel | dx | dr | dt | in95 |"
                                      for s in TRAIN_SCENES) + " ms/frame |",
             "|---|" + "---:|" * (5 * len(TRAIN_SCENES) + 1)]
    kinds = ["refine-off", ODOMETRY_ROWS[0], ODOMETRY_ROWS[1], "refine-on", SMOOTHED_ROW]
    kinds = [k for k in kinds if k in ("refine-off", "refine-on")
             or any(k in results.get(scene, {}) for scene in TRAIN_SCENES)]
    for kind in kinds:
        cells, ms = [], []
        for scene in TRAIN_SCENES:
            m = results.get(scene, {}).get(kind)
            if m is None:
                cells += ["n/a"] * 5
                continue
            cells += [_fmt(m.get(k)) for k in METRICS + ("in95",)]
            if np.isfinite(m.get("ms_per_frame", float("nan"))):
                ms.append(m["ms_per_frame"])
        lines.append(f"| {label}, {kind} | " + " | ".join(cells)
                     + f" | {_fmt(np.mean(ms)) if ms else 'n/a'} |")
    if protocol == "one-step" and condition == "ideal":
        for row in ("ViewBirdiformer-I", "ViewBirdiformer-I w/ post-processing", "GeoVB-SF"):
            p = []
            for scene in TRAIN_SCENES:
                p += [_fmt(x) for x in PAPER[row][scene]] + ["—"]
            lines.append(f"| *paper: {row}* | " + " | ".join(p) + " | |")
    rows = {f"{label}, {kind}": {s: results[s][kind] for s in TRAIN_SCENES
                                 if kind in results.get(s, {})} for kind in kinds}
    return "\n".join(lines) + _counts_line(rows)


def _refine_checkpoint(refine_model: str, scene: str) -> str:
    """The file name ``--refine-model`` reads for ``scene``'s refine row."""
    return {"default": REFINE_DEFAULT, "shipped": REFINE_SHIPPED}.get(
        refine_model, f"vb_i_{scene}_noisy.pt")


def _checkpoint_names(a) -> set[str]:
    """The file names ``a.table`` reads from ``--checkpoints``."""
    names = set()
    if a.table in ("network", "both"):
        names |= {pattern.format(scene=scene) for pattern, _ in NETWORK_ROWS.values()
                  for scene in TRAIN_SCENES}
    if a.table in ("refine", "both"):
        names |= {_refine_checkpoint(a.refine_model, scene) for scene in TRAIN_SCENES}
    return names


def main(argv=None) -> int:
    from .errors import quiet_pipe

    quiet_pipe(argv)
    p = ArgumentParser(prog="python -m hybrid_vb.evaluate", description=plain(__doc__),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--table", choices=("network", "refine", "both"), default="both",
                   help="network: Table I's rows, the networks alone; refine: refine-off vs "
                   "refine-on; both (default)")
    p.add_argument("--protocols", nargs="+", default=["one-step", "rollout"],
                   choices=("one-step", "rollout"),
                   help="one-step: the network reads the true state of the frame before; "
                   "rollout: its own estimates from frame 0 on, what a user gets (default: "
                   "both)")
    p.add_argument("--conditions", nargs="+", default=["ideal", "noisy"],
                   choices=("ideal", "noisy"),
                   help="the test data's boxes: ideal (exact) or noisy (1 px std per box edge, "
                   "5 %% missed, true heights N(1.7, 0.07) m while the file states 1.7); "
                   "default: both")
    p.add_argument("--checkpoints", type=Path, default=CK_DIR, metavar="FOLDER",
                   help="the folder the checkpoints are read from, by their shipped names "
                   "(default: the package's hybrid_vb/checkpoints; a missing one's row is left "
                   "out)")
    p.add_argument("--max-sequences", type=int, default=None, metavar="N",
                   help="evenly spaced subset of each test part (quick looks); without --out "
                   "the tables then go to results/max<N>, not over the shipped full tables")
    p.add_argument("--refine-model", choices=("default", "shipped", "per-scene"),
                   default="default",
                   help="refine table's model: default = ViewBirdiformer-I trained on the "
                   "three scenes' intra train parts (vb_i_all_noisy.pt, the paper's model; "
                   "the shipped tables), shipped = the model `smooth` uses (vb_r_all_noisy.pt, "
                   "that one fine-tuned on its own rollouts), per-scene = each scene's "
                   "ViewBirdiformer-I (vb_i_<scene>_noisy.pt)")
    p.add_argument("--odometry", choices=("none", "wheel", "gyro"), default="none",
                   help="refine table: add simulated odometry to the test sequences (as "
                   "'data build --odometry'); rows for dead reckoning and the hybrid without "
                   "odometry are added (the rollout: one-step reads no odometry, and its "
                   "table says so), and the tables are written as <table>_<kind>.md and "
                   ".json: table_refine_<kind> with --table refine, table_network_<kind> "
                   "with --table network, table_<kind> with --table both, the default "
                   "(default: none)")
    p.add_argument("--odometry-seed", type=int, default=0,
                   help="with --odometry: the simulated readings' seed (default 0)")
    p.add_argument("--out", type=Path, default=None, metavar="FOLDER",
                   help="where the markdown and JSON tables go (default: results, the shipped "
                   "tables, which a full run overwrites; with --max-sequences N results/max<N>)")
    parallel.add_arguments(p, "refine table's test sequences (one task per sequence; the "
                           "network table runs here)")
    a = p.parse_args(argv)
    if a.max_sequences is not None and a.max_sequences < 1:
        p.error(f"--max-sequences must be >= 1, got {a.max_sequences}")
    if a.odometry_seed < 0:
        p.error(f"--odometry-seed must be >= 0, got {a.odometry_seed}")
    if a.out is None:
        a.out = Path("results" if a.max_sequences is None else f"results/max{a.max_sequences}")
    made = missing_part(a.out)  # what of --out this run creates: removed if left empty
    try:
        rc = _run(a, argv)
    except KeyboardInterrupt:
        print("interrupted; no table written (evaluate writes its tables once all are "
              "computed)", file=sys.stderr)
        rc = 130
    if rc != 0:
        remove_if_empty(a.out, made)
    return rc


def _check_checkpoints(a) -> None:
    """``--checkpoints`` is a folder holding a model the table reads (a one-line
    :class:`ConfigError` if not), every model it reads loads (a damaged one failed when its
    row was reached, the rows computed before it lost) and each refine-table model drives the
    smoother; a warning, as ``smooth`` gives, for each refine-table model without a smoother
    calibration."""
    from .estimator import is_calibrated, uncalibrated_note
    from .model.checkpoint import load_checkpoint

    if not a.checkpoints.exists():
        raise ConfigError(f"--checkpoints {a.checkpoints}: no such folder")
    if not a.checkpoints.is_dir():
        raise ConfigError(f"--checkpoints {a.checkpoints}: not a folder; evaluate reads a folder "
                          "of checkpoints by their shipped names (score the results of smooth "
                          "--checkpoint FILE with python -m hybrid_vb.score)")
    wanted = _checkpoint_names(a)
    if not any((a.checkpoints / n).is_file() for n in wanted):
        raise ConfigError(f"--checkpoints {a.checkpoints}: none of the models this table "
                          f"reads by name is there ({', '.join(sorted(wanted)[:4])}, ...); "
                          "evaluate reads the shipped names (rename yours, or score "
                          "smooth --checkpoint's results with python -m hybrid_vb.score)")
    refine = ({_refine_checkpoint(a.refine_model, s) for s in TRAIN_SCENES}
              if a.table in ("refine", "both") else set())
    uncalibrated = []
    for name in sorted(wanted):  # each loaded once, a fraction of a second each
        ck = a.checkpoints / name
        if not ck.is_file():
            continue
        model, _, calib, _ = load_checkpoint(ck, name="--checkpoints")
        if name in refine and not getattr(model, "predicts_camera", True):
            raise ConfigError(f"--checkpoints {ck}: a TransMotion model estimates no camera; "
                              "the refine table needs a ViewBirdiformer checkpoint")
        if name in refine and not is_calibrated(calib):
            uncalibrated.append(ck)
    for ck in uncalibrated:
        print(f"warning: {uncalibrated_note(ck)}", file=sys.stderr)


def _run(a, argv) -> int:
    """The tables of parsed arguments ``a``: computed, printed and written to ``--out``."""
    command = "python -m hybrid_vb.evaluate " + " ".join(argv if argv is not None
                                                        else sys.argv[1:])
    np.seterr(all="ignore")
    out = {"command": command.strip(), "machine": f"{platform.processor() or platform.machine()}"
           f", {platform.python_implementation()} {platform.python_version()}, 1 thread",
           "network": {}, "refine": {}}
    md = [f"Command: `{out['command']}`  \nMachine: {out['machine']}\n", LEGEND]
    try:
        _check_checkpoints(a)  # first: a refused run makes no --out folder
        check_writable(a.out, f"--out {a.out}")  # before the hour of work, not after it
        # a bad --ray address: now, not at the refine table's first row
        backend = parallel.from_args(a, check=a.table in ("refine", "both"))
        for cond in a.conditions:
            for proto in a.protocols:
                key = f"{proto}/{cond}"
                if a.table in ("network", "both"):
                    res = {}
                    for row, (pattern, split) in NETWORK_ROWS.items():
                        for scene in TRAIN_SCENES:
                            ck = a.checkpoints / pattern.format(scene=scene)
                            if not ck.is_file():
                                continue
                            seqs = test_sequences(scene, split, cond, a.max_sequences)
                            res.setdefault(row, {})[scene] = evaluate_network(ck, seqs, proto)
                            print(f"{key} {row} {scene}: " + ", ".join(
                                f"{k}={res[row][scene].get(k, float('nan')):.3f}"
                                for k in METRICS if k in res[row][scene]), file=sys.stderr)
                    out["network"][key] = res
                    md += [f"\n### Network alone, {proto} protocol, {cond} test data\n",
                           network_markdown(res, proto, cond)]
                if a.table in ("refine", "both"):
                    res = {}
                    for scene in TRAIN_SCENES:
                        ck = a.checkpoints / _refine_checkpoint(a.refine_model, scene)
                        if not ck.is_file():
                            continue
                        seqs = test_sequences(scene, "intra", cond, a.max_sequences)
                        if a.odometry != "none":
                            from .data.odometry import OdometryConfig, with_odometry

                            seqs = [with_odometry(q, OdometryConfig(kind=a.odometry),
                                                  a.odometry_seed) for q in seqs]
                        res[scene] = evaluate_refine(ck, seqs, proto, backend)
                        print(f"{key} refine {scene}: off dx {res[scene]['refine-off']['dx']:.3f}"
                              f" on dx {res[scene]['refine-on']['dx']:.3f}", file=sys.stderr)
                    out["refine"][key] = res
                    md += [f"\n### Refine-off vs refine-on, {proto} protocol, {cond} test data\n",
                           refine_markdown(res, proto, cond, REFINE_LABEL[a.refine_model])]
                    if a.odometry != "none" and proto == "one-step":
                        md.append(f"\nOne-step: the simulated {a.odometry} readings are not "
                                  "used (each frame starts from the true pose of the frame "
                                  "before): no odometry rows.\n")
    except HybridVBError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = "\n".join(md) + "\n"
    print(text)
    name = {"network": "table_network", "refine": "table_refine", "both": "table"}[a.table]
    if a.odometry != "none":
        name += f"_{a.odometry}"
    try:
        write_text_atomic(a.out / f"{name}.md", text)
        write_text_atomic(a.out / f"{name}.json", json_text(out))
    except OSError as exc:  # the tables are printed above: nothing computed is lost
        print(f"error: --out {a.out}: {exc.strerror or type(exc).__name__} (the tables are "
              "printed above)", file=sys.stderr)
        return 2
    print(f"wrote {a.out / (name + '.md')} and .json", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
