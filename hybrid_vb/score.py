"""``python -m hybrid_vb.score SEQ_DIR RES_DIR``: metrics from written files only (or
``score SEQ.npz RESULT.npz`` for one file).

Pairs every ``<name>.npz`` of SEQ_DIR (with ground truth) with ``<name>.result.npz`` of RES_DIR
and prints the pooled metrics of the refined estimate (``camera`` / ``positions`` /
``positions_cov``, and the share of camera positions and yaws inside their 95 % regions from
``camera_cov``: camera in95, 2 dof; yaw in95, 1 dof) and of the network alone (``raw_*``; "-"
where a file has no covariance), in the result's protocol, and the ratios
refined / network of dx and dt with 95 % intervals from a paired bootstrap over the sequences
(is a difference more than the luck of which sequences were drawn?), and per sequence: the
medians of the sequences' own means, on how many sequences the refined estimate is below, and
the ratio once the sequence with the largest summed error is left out (a long walk that
diverged can decide a pooled mean). It reads nothing but the
two files, so it scores results from any estimator that writes FORMAT.md's ``result.npz``.
Under the table: how many observed entries (with ground truth) each row has no estimate for;
they are left out of its dx, dx_rel and in95, so a row that lacks any is warned about on
stderr (its numbers and ratios are over other entries than a complete estimate's), and how
many it estimated with a covariance that is not finite positive definite: no 95 % region, so
in95 counts them outside it (camera / yaw in95 likewise; a covariance key that is NaN
throughout is none: "-").
One-step and rollout results (a baseline's included) are not pooled: a mix is refused, naming
a file of each; score each protocol on its own. A result not in the first camera's frame
(``camera[0]`` or ``raw_camera[0]`` more than 1e-6 from [0, 0, 0], FORMAT.md) is refused in
one line naming the key: the truth is moved into that frame to be compared.

``--baseline BASE_DIR``: also the network alone of another run's result files of the same
sequences (e.g. an older checkpoint's ``--refine off``), and the ratios of this run's refined
estimate to it. With ``--common`` a sequence the baseline has no result for is left out of
every row (counted in the header) instead of refused: e.g. an older model that cannot read
some files.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .cli_text import ArgumentParser, plain
from .errors import ConfigError, FormatError, HybridVBError, run_cli
from .input_digest import check_made_from
from .metrics import error_terms, per_sequence, ratio_interval, summarize
from .npzio import check_distinct, check_output_file, json_text, write_text_atomic
from .sequence import load_result, load_sequence

#: the legend printed under the table (FORMAT.md, "Metrics")
COLUMNS = ("columns (FORMAT.md, Metrics): dx, the pedestrians' mean world position error; "
           "dx_rel, the same seen from the previous frame's camera (each side in its own "
           "camera: the drift taken out); dr, the mean error of each step's turn; dt, the "
           "camera's mean position error; in95, the share of positions inside their 95 % "
           "ellipse (0.95 when the covariances are honest); NEES mean, their mean squared "
           "Mahalanobis error (2 when honest); camera / yaw in95, the same share for the "
           "camera's position and yaw")
RAW, BASE = "network alone (raw_*)", "baseline network alone (its raw_*)"
#: how far from [0, 0, 0] a result's camera[0] may be (FORMAT.md: the first camera's frame)
FIRST_CAMERA_TOL = 1e-6


def _cell(v: float, fmt: str = ".3f") -> str:
    """A number of the table, "-" where there is none (NaN: no covariance, no truth)."""
    return "-" if not np.isfinite(v) else f"{v:{fmt}}"


def _raw_terms(seq, res):
    return error_terms(seq, res.raw_camera, res.raw_positions, res.protocol,
                       res.extras.get("raw_positions_cov"), res.extras.get("raw_camera_cov"))


def _kind(res) -> str:
    """What made a result: ``"refine on, batch estimate, MODEL:HASH"`` (the keys smooth
    writes; "?" where a result from elsewhere has none)."""
    def key(name):
        v = res.extras.get(name)
        return "?" if v is None else str(v)

    refine = key("refine")
    if refine == "off":
        return f"refine off (the network alone), {key('checkpoint')}"
    return f"refine {refine}, {key('estimate_kind')} estimate, {key('checkpoint')}"


def _check_first_camera(res, where: str) -> None:
    """Refuse (one line naming the key) a result whose ``camera[0]`` or ``raw_camera[0]`` is
    not the identity: FORMAT.md's result is in the first camera's frame, where the truth is
    moved to be compared; one in another frame (the dataset's world) would be scored off by
    that frame's offset."""
    for key in ("camera", "raw_camera"):
        c0 = np.asarray(getattr(res, key)[0], dtype=float)
        if not (np.abs(c0) <= FIRST_CAMERA_TOL).all():  # NaN too
            raise FormatError(f"{where}: key '{key}': {key}[0] is "
                              f"[{', '.join(f'{v:.6g}' for v in c0)}], not the identity "
                              "[0, 0, 0]: a result is in the first camera's frame (FORMAT.md; "
                              "move it there with T[0]^-1)")


def _one_protocol(seen: dict[str, Path], protocol: str, path: Path) -> None:
    """Record ``path``'s protocol in ``seen``; a second one is refused: one-step errors (from
    the true previous state) and rollout errors (the estimate's own) do not pool."""
    other = next((p for k, p in seen.items() if k != protocol), None)
    if other is not None:
        raise HybridVBError(f"{path}: a {protocol} result, but {other} is a "
                            f"{next(iter(seen))} one: score each protocol on its own")
    seen.setdefault(protocol, path)


def score(seq_dir: Path, res_dir: Path, baseline_dir: Path | None = None,
          common: bool = False) -> dict:
    """Pooled metrics of ``res_dir``'s results against ``seq_dir``'s truth (see the module
    docstring); with ``baseline_dir`` also its network alone and the ratios to it (``common``:
    on the sequences both have, else every scored sequence needs a baseline result)."""
    terms = {"refined": [], RAW: []}
    if baseline_dir is not None:
        terms[BASE] = []
    protocols: dict[str, Path] = {}  # protocol -> the first result file of it
    kinds: dict[str, int] = {}  # "refine on, batch, vb_r_all_noisy.pt:5d86..." -> results
    missing = missing_base = 0
    unmatched: list[str] = []  # the first few sequences without a result, by name
    for where, p in (("sequences", seq_dir), ("results", res_dir), ("--baseline", baseline_dir)):
        if p is not None and not p.exists():
            raise HybridVBError(f"{where} {p}: no such file or folder")
    seqs = [seq_dir] if seq_dir.is_file() else sorted(
        p for p in seq_dir.glob("*.npz") if not p.name.endswith(".result.npz"))
    for where, p in (("results", res_dir), ("--baseline", baseline_dir)):
        if p is not None and p.is_file() and not seq_dir.is_file():
            raise HybridVBError(f"{where} {p}: a single result file scores a single sequence "
                                f"file; {seq_dir} is a folder (give its results' folder)")

    def result_of(folder: Path, sp: Path) -> Path:  # a file given as such, or by name
        return folder if folder.is_file() else folder / f"{sp.name[:-4]}.result.npz"

    for sp in seqs:
        rp = result_of(res_dir, sp)
        if not rp.is_file():
            missing += 1
            if len(unmatched) < 5:
                unmatched.append(sp.name)
            continue
        bp = None if baseline_dir is None else result_of(baseline_dir, sp)
        if bp is not None and not bp.is_file():
            if not common:
                raise HybridVBError(f"--baseline: {bp} is missing (it must hold a result for "
                                    "every sequence scored; --common scores the sequences "
                                    "both have)")
            missing_base += 1
            continue
        seq, res = load_sequence(sp), load_result(rp)
        if not seq.has_ground_truth:
            raise HybridVBError(f"{sp}: no ground truth to score against")
        if res.camera.shape[0] != seq.T or res.positions.shape[1] != seq.N:
            raise HybridVBError(f"{rp}: shapes do not match {sp}")
        check_made_from(res, seq, str(rp), str(sp))
        _check_first_camera(res, str(rp))
        _one_protocol(protocols, res.protocol, rp)
        kind = _kind(res)
        kinds[kind] = kinds.get(kind, 0) + 1
        terms["refined"].append(error_terms(seq, res.camera, res.positions, res.protocol,
                                            res.positions_cov, res.camera_cov))
        terms[RAW].append(_raw_terms(seq, res))
        if bp is not None:
            base = load_result(bp)
            if base.camera.shape[0] != seq.T or base.positions.shape[1] != seq.N:
                raise HybridVBError(f"{bp}: shapes do not match {sp}")
            check_made_from(base, seq, str(bp), str(sp))
            _check_first_camera(base, str(bp))
            _one_protocol(protocols, base.protocol, bp)
            terms[BASE].append(_raw_terms(seq, base))
    if not terms["refined"]:
        raise HybridVBError(f"no result files in {res_dir} match the sequences of {seq_dir}")
    out = {k: summarize(v) for k, v in terms.items()}
    def ratios(ref):
        return {k: dict(zip(("ratio", "low", "high"),
                            ratio_interval(terms["refined"], terms[ref], k)))
                | {"per_sequence": per_sequence(terms["refined"], terms[ref], k)}
                for k in ("dx", "dt")}

    out["ratio_refined_over_raw"] = ratios(RAW)
    if baseline_dir is not None:
        out["ratio_refined_over_baseline"] = ratios(BASE)
    out["protocol"] = next(iter(protocols))
    out["kinds"] = kinds
    out["unmatched_sequences"] = missing
    out["unmatched_names"] = unmatched
    out["without_baseline"] = missing_base
    return out


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="python -m hybrid_vb.score", description=plain(__doc__),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sequences", type=Path,
                   help="a folder of sequence files with ground truth (results in it are "
                   "skipped), or one sequence file")
    p.add_argument("results", type=Path,
                   help="the folder of their NAME.result.npz, or one result file")
    p.add_argument("--baseline", type=Path, default=None, metavar="BASE_DIR",
                   help="result files of another run of the same sequences: also score its "
                   "network alone, and the ratios of this run's refined estimate to it")
    p.add_argument("--common", action="store_true",
                   help="with --baseline: score only the sequences both runs have a result "
                   "for (else a missing baseline result is an error)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE",
                   help="also write the scores (every row, the ratios, the counts) to this JSON "
                   "file (never one the command reads)")
    return p


def _read(a):
    """``(what, path)`` of everything score reads: the arguments, and a folder's files."""
    for what, p in (("the sequences read", a.sequences), ("the results read", a.results),
                    ("--baseline", a.baseline)):
        if p is not None:
            yield what, p
            if p.is_dir():
                yield from ((f"a file of {what} {p}", f) for f in p.glob("*.npz"))


def _ratio(v: float) -> str:
    return "-" if not np.isfinite(v) else f"x{v:.3f}"


def run(a) -> int:
    if a.common and a.baseline is None:
        raise ConfigError("--common needs --baseline")
    if a.json is not None:  # before the work, and never over an input
        check_distinct([("--json", a.json)], list(_read(a)))
        check_output_file(a.json, f"--json {a.json}", "FILE.json")
    np.seterr(all="ignore")
    out = score(a.sequences, a.results, a.baseline, a.common)
    _print(out)
    if a.json:
        write_text_atomic(a.json, json_text(out))
    return 0


def _print(out: dict) -> None:
    n = out["refined"]["n_sequences"]
    print(f"{out['protocol']} protocol, {n} sequence{'s' if n != 1 else ''} "
          f"({out['unmatched_sequences']} without a result"
          + (": " + ", ".join(out["unmatched_names"])
             + (", ..." if out["unmatched_sequences"] > len(out["unmatched_names"]) else "")
             if out["unmatched_names"] else "")
          + (f", {out['without_baseline']} left out without a baseline result"
             if out["without_baseline"] else "") + "):")
    kinds = out["kinds"]
    if len(kinds) == 1:
        print(f"results: {next(iter(kinds))}")
    else:  # pooled all the same, but the user should know
        print("warning: the results were made differently and are pooled: " + "; ".join(
            f"{k} ({v})" for k, v in sorted(kinds.items())), file=sys.stderr)
    if any(k.startswith("refine off") for k in kinds):
        print("note: refine-off results: 'refined' below is the network alone again",
              file=sys.stderr)
    print("| estimate | dx [m] | dx_rel [m] | dr [rad] | dt [m] | in95 | NEES mean | "
          "camera in95 | yaw in95 |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for k in (BASE, RAW, "refined"):
        if k not in out:
            continue
        m = out[k]
        print(f"| {k} | " + " | ".join(_cell(m[c], f) for c, f in (
            ("dx", ".3f"), ("dx_rel", ".3f"), ("dr", ".4f"), ("dt", ".3f"), ("in95", ".3f"),
            ("nees_mean", ".2f"), ("camera_in95", ".3f"), ("yaw_in95", ".3f"))) + " |")
    print(COLUMNS)
    _print_counts(out)
    for key, name in (("ratio_refined_over_raw", "network alone"),
                      ("ratio_refined_over_baseline", "baseline network alone")):
        if key in out:
            r = out[key]
            print(f"refined / {name}: " + ", ".join(
                f"{k} {_ratio(r[k]['ratio'])}"
                + (f" [{_cell(r[k]['low'])}, {_cell(r[k]['high'])}]" if n > 1 else "")
                for k in r) + (" (95 % paired bootstrap over sequences)" if n > 1 else ""))
            if n < 2:  # one sequence: no interval, no sequence to leave out
                continue
            print("  per sequence: " + "; ".join(
                f"{k} median {_cell(q['median_a'])} against {_cell(q['median_b'])}, below on "
                f"{q['a_below']} of {q['n']}, {_ratio(q['ratio_without_worst'])} without the "
                "worst sequence" for k in r for q in [r[k]["per_sequence"]]))


def _print_counts(out: dict) -> None:
    """The entries behind the table: the observed ones each row has no estimate for (left out
    of dx, dx_rel and in95) and the estimated ones without a usable covariance (outside their
    95 % region in in95), with a warning on stderr for each row that has any."""
    rows = [k for k in (BASE, RAW, "refined") if k in out]
    m = out["refined"]
    n_truth = m["n_observed"] - m["n_no_truth"]
    print(f"observed entries with ground truth: {n_truth}"
          + (f" ({m['n_no_truth']} more without: false tracks, not scored)"
             if m["n_no_truth"] else "")
          + "; without an estimate: " + ", ".join(f"{k} {out[k]['n_missing']}" for k in rows))
    print("estimated with a covariance that is not finite positive definite (outside its 95 % "
          "region in in95): " + ", ".join(f"{k} {out[k]['n_bad_cov']}" for k in rows))
    for k in rows:
        miss, bad, badc = (out[k][c] for c in ("n_missing", "n_bad_cov", "n_bad_camera_cov"))
        if miss:
            print(f"warning: {k}: {miss} of {n_truth} observed entries have no estimate: its "
                  f"dx, dx_rel and in95 are over the other {n_truth - miss} only, and a ratio "
                  "to or from it compares other entries than a complete estimate's",
                  file=sys.stderr)
        if bad:
            print(f"warning: {k}: {bad} of {n_truth - miss} estimated positions have a "
                  "covariance that is not finite positive definite: in95 counts them outside "
                  "their 95 % region (NEES mean leaves them out)", file=sys.stderr)
        if badc:
            print(f"warning: {k}: {badc} camera poses (t >= 1) have a covariance block that "
                  "is not finite positive definite: camera / yaw in95 count them outside",
                  file=sys.stderr)


def main(argv=None) -> int:
    from .errors import quiet_pipe

    quiet_pipe(argv)
    return run_cli(run, build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
