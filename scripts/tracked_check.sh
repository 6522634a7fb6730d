#!/usr/bin/env bash
# Tracker-like input (issue "Real inputs"): render held-out test parts under `noisy` and under
# `tracked` (the same detections plus false positives, re-linked by SORT: ID switches,
# fragments, false tracks), run the main job on both and score both from the written files.
# Every EVERY-th sequence of a scene is used (the same observers under both conditions).
# Usage: scripts/tracked_check.sh [OUT_DIR] [EVERY] [SCENES...]
# CHECKPOINT=CKPT runs smooth with that model instead of its default.
#        (default: runs/tracked, 1, zara1 zara2 zara3 students001 uni_examples)
set -euo pipefail
cd "$(dirname "$0")/.."
[ -f .venv/bin/activate ] && . .venv/bin/activate
out=${1:-runs/tracked}
every=${2:-1}
shift 2 || true
scenes=${*:-zara1 zara2 zara3 students001 uni_examples}
for s in $scenes; do
  for c in noisy tracked; do
    python -m hybrid_vb.data build --scene "$s" --condition "$c" --split intra --part test \
      --out "$out/$s/all_$c" --quiet > /dev/null
    mkdir -p "$out/$s/$c"
    ls "$out/$s/all_$c"/*.npz | awk "NR % $every == 0" | xargs -I{} cp {} "$out/$s/$c/"
    python -m hybrid_vb.smooth ${CHECKPOINT:+--checkpoint "$CHECKPOINT"} "$out/$s/$c" --out "$out/$s/res_$c" --quiet --estimate online || true
    echo "== $s, $c (rollout, refine on vs network alone, default camera) =="
    python -m hybrid_vb.score "$out/$s/$c" "$out/$s/res_$c" --json "$out/$s/score_$c.json"
  done
done
