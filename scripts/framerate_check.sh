#!/usr/bin/env bash
# The frame-rate check (issue "Real inputs"): render held-out test parts at ETH/UCY's 2.5 Hz,
# upsample them 10x to 25 fps (the source frames keep their boxes), run the main job on both
# and score both from the written files. A 25 fps run scores every input row (the keyframes and
# the interpolated rows between them).
# Usage: scripts/framerate_check.sh [OUT_DIR] [SCENES...]   (default: runs/framerate, zara1 students001)
# CHECKPOINT=CKPT runs smooth with that model instead of its default.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -f .venv/bin/activate ] && . .venv/bin/activate
out=${1:-runs/framerate}
shift || true
scenes=${*:-zara1 students001}
for s in $scenes; do
  python -m hybrid_vb.data build --scene "$s" --condition noisy --split intra --part test \
    --out "$out/$s/seq" --quiet
  python -m hybrid_vb.data upsample "$out/$s/seq" --factor 10 --out "$out/$s/seq25"
  for r in seq seq25; do
    python -m hybrid_vb.smooth ${CHECKPOINT:+--checkpoint "$CHECKPOINT"} "$out/$s/$r" --out "$out/$s/res_$r" --quiet --estimate online
    echo "== $s, $r (rollout, noisy, refine on vs network alone) =="
    python -m hybrid_vb.score "$out/$s/$r" "$out/$s/res_$r" --json "$out/$s/score_$r.json"
  done
done
