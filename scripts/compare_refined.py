"""Two runs' refined estimates on the same files, paired: per held-out scene and pooled, the
ratio NEW / OLD of dx and dt with a 95 % paired bootstrap interval (e.g. a calibration change,
the old run's result folder kept aside before the re-run).

    python scripts/compare_refined.py NEW_RESULTS OLD_RESULTS SEQUENCES
    python scripts/compare_refined.py runs/batch_check/res_online \
        runs/batch_check/res_online_before runs/batch_check/all
    python scripts/compare_refined.py --raw NEW_RESULTS OLD_RESULTS SEQUENCES

``--raw``: the two runs' networks alone (``raw_*``) instead. Beside each ratio, per sequence
(:func:`hybrid_vb.metrics.per_sequence`): on how many sequences NEW is below, and the ratio
without the sequence with the largest summed error.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys

from hybrid_vb.errors import ConfigError, run_cli
from hybrid_vb.metrics import error_terms, per_sequence, ratio_interval
from hybrid_vb.sequence import load_result, load_sequence

SCENES = ("zara1", "zara2", "zara3", "students001", "uni_examples")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("new", help="result folder of the run compared (NAME.result.npz)")
    p.add_argument("old", help="result folder of the run it is compared with")
    p.add_argument("sequences", help="folder of the sequence files, with ground truth")
    p.add_argument("--raw", action="store_true", help="compare the networks alone (raw_*)")
    return run_cli(_compare, p.parse_args(argv))


def _compare(a) -> int:
    cam, pos = ("raw_camera", "raw_positions") if a.raw else ("camera", "positions")
    for what, d in (("NEW_RESULTS", a.new), ("OLD_RESULTS", a.old), ("SEQUENCES", a.sequences)):
        if not os.path.isdir(d):
            raise ConfigError(f"{what} {d}: not a folder")
    files = [f for f in sorted(glob.glob(os.path.join(a.sequences, "*.npz")))
             if not f.endswith(".result.npz")]
    if not files:
        raise ConfigError(f"SEQUENCES {a.sequences}: no sequence files (*.npz); the arguments "
                          "are NEW_RESULTS OLD_RESULTS SEQUENCES, in that order")
    terms: dict[str, tuple[list, list]] = {}
    for f in files:
        name = os.path.basename(f)
        res = name[:-len(".npz")] + ".result.npz"
        seq = load_sequence(f)
        if not seq.has_ground_truth:
            raise ConfigError(f"{f}: no ground truth to score against (is SEQUENCES the third "
                              "argument?)")
        new, old = (load_result(os.path.join(d, res)) for d in (a.new, a.old))
        scene = next((s for s in SCENES if name.startswith(s + "_")), "other")
        for k in (scene, "pooled"):
            n, o = terms.setdefault(k, ([], []))
            n.append(error_terms(seq, getattr(new, cam), getattr(new, pos), "rollout"))
            o.append(error_terms(seq, getattr(old, cam), getattr(old, pos), "rollout"))
    print("| scene (sequences) | dx new / old | dt new / old | per sequence: new below on, "
          "dx; dt | without the worst sequence, dx; dt |\n|---|---|---|---|---|")
    for k in [s for s in SCENES if s in terms] + ["pooled"]:
        n, o = terms[k]
        cells = [f"x{r:.3f} [{lo:.3f}, {hi:.3f}]"
                 for r, lo, hi in (ratio_interval(n, o, key) for key in ("dx", "dt"))]
        q = [per_sequence(n, o, key) for key in ("dx", "dt")]
        cells.append("; ".join(f"{x['a_below']} of {x['n']}" for x in q))
        cells.append("; ".join(f"x{x['ratio_without_worst']:.3f}" for x in q))
        print(f"| {k} ({len(n)}) | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
