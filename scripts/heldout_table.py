"""The per-scene markdown table of a ``BASELINE=CKPT scripts/batch_check.sh OUT`` run, from the
score files it wrote (``OUT/score_{online,batch}_{scene}.json``): the baseline's network alone,
this run's network alone, the default estimate of ``smooth`` (the batch) and the online one,
with their ratios to the baseline and to this run's network alone (95 % paired bootstrap
intervals where given) and in95.

    python scripts/heldout_table.py runs/batch_check
"""

import json
import sys
from pathlib import Path

SCENES = (("zara1", "Zara 1"), ("zara2", "Zara 2"), ("zara3", "Zara 3"),
          ("students001", "Students 001"), ("uni_examples", "uni_examples"), ("all", "pooled"))
BASE, RAW = "baseline network alone (its raw_*)", "network alone (raw_*)"


def ratio(r: dict, interval: bool = True) -> str:
    x = f"x{r['ratio']:.2f}"
    return f"{x} [{r['low']:.2f}, {r['high']:.2f}]" if interval else x


def main(out: Path) -> None:
    print("| scene (sequences) | first: network alone dx / dt | network alone dx / dt | "
          "**default** (`batch`) dx / dt | default / first | default / network | "
          "`--estimate online` dx / dt | online / network | in95 default / online |")
    print("|---|---|---|---|---|---|---|---|---|")
    for key, name in SCENES:
        on = json.loads((out / f"score_online_{key}.json").read_text())
        ba = json.loads((out / f"score_batch_{key}.json").read_text())
        if BASE not in on:
            raise SystemExit(f"{out}: run with BASELINE=CKPT (no baseline in the scores)")
        b, n, o, t = on[BASE], on[RAW], on["refined"], ba["refined"]
        pooled = key == "all"
        bb, rn = ba["ratio_refined_over_baseline"], ba["ratio_refined_over_raw"]
        on_n = on["ratio_refined_over_raw"]
        bold = "**" if pooled else ""
        print(f"| {bold}{name}{bold} ({t['n_sequences']}) | {b['dx']:.2f} / {b['dt']:.2f} | "
              f"{n['dx']:.2f} / {n['dt']:.2f} | {bold}{t['dx']:.2f} / {t['dt']:.2f}{bold} | "
              f"{ratio(bb['dx'])} / {ratio(bb['dt'])} | "
              f"{ratio(rn['dx'], pooled)} / {ratio(rn['dt'], pooled)} | "
              f"{o['dx']:.2f} / {o['dt']:.2f} | {ratio(on_n['dx'], pooled)} / "
              f"{ratio(on_n['dt'], pooled)} | {t['in95']:.2f} / {o['in95']:.2f} |")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/batch_check"))
