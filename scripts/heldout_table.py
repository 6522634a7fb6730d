"""The per-scene markdown table of a ``BASELINE=CKPT scripts/batch_check.sh OUT`` run, from the
score files it wrote (``OUT/score_{online,batch}_{scene}.json``): the baseline's network alone,
this run's network alone, online and batch, with the ratios to the baseline (95 % paired
bootstrap intervals) and in95.

    python scripts/heldout_table.py runs/batch_check
"""

import json
import sys
from pathlib import Path

SCENES = (("zara1", "Zara 1"), ("zara2", "Zara 2"), ("zara3", "Zara 3"),
          ("students001", "Students 001"), ("uni_examples", "uni_examples"), ("all", "pooled"))
BASE, RAW = "baseline network alone (its raw_*)", "network alone (raw_*)"


def ratio(r: dict) -> str:
    return f"x{r['ratio']:.3f} [{r['low']:.3f}, {r['high']:.3f}]"


def main(out: Path) -> None:
    print("| scene (sequences) | baseline alone dx / dt | new network alone dx / dt | online "
          "dx / dt | online / baseline dx; dt | batch dx / dt | batch / baseline dx; dt | "
          "in95 online / batch |")
    print("|---|---|---|---|---|---|---|---|")
    for key, name in SCENES:
        on = json.loads((out / f"score_online_{key}.json").read_text())
        ba = json.loads((out / f"score_batch_{key}.json").read_text())
        if BASE not in on:
            raise SystemExit(f"{out}: run with BASELINE=CKPT (no baseline in the scores)")
        b, n, o, t = on[BASE], on[RAW], on["refined"], ba["refined"]
        ro, rb = on["ratio_refined_over_baseline"], ba["ratio_refined_over_baseline"]
        bold = "**" if key == "all" else ""
        print(f"| {bold}{name}{bold} ({o['n_sequences']}) | {b['dx']:.3f} / {b['dt']:.3f} | "
              f"{n['dx']:.3f} / {n['dt']:.3f} | {o['dx']:.3f} / {o['dt']:.3f} | "
              f"{ratio(ro['dx'])}; {ratio(ro['dt'])} | {t['dx']:.3f} / {t['dt']:.3f} | "
              f"{ratio(rb['dx'])}; {ratio(rb['dt'])} | {o['in95']:.3f} / {t['in95']:.3f} |")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/batch_check"))
