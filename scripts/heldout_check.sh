#!/usr/bin/env bash
# Issue 4's acceptance check, as a new user would run it: render the held-out scenes with a
# camera the network never saw (640x480, 90 deg FOV, 1.2 m high: a robot's), noisy condition,
# run the main job (rollout, refine on) over each folder and print the pooled tables.
# Usage: scripts/heldout_check.sh [OUT_DIR] [SCENES...]   (default: runs/heldout, all four)
# CHECKPOINT=CKPT runs smooth with that model instead of its default.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -f .venv/bin/activate ] && . .venv/bin/activate
out=${1:-runs/heldout}
shift || true
scenes=${*:-zara1 zara2 zara3 students001}
for s in $scenes; do
  python -m hybrid_vb.data build --scene "$s" --condition noisy --split intra --part test \
    --image-size 640 480 --fov 90 --camera-height 1.2 --out "$out/$s/seq" --quiet
  python -m hybrid_vb.smooth ${CHECKPOINT:+--checkpoint "$CHECKPOINT"} "$out/$s/seq" --out "$out/$s/res" --quiet --estimate online
  python -m hybrid_vb.score "$out/$s/seq" "$out/$s/res" --json "$out/$s/score.json"
done
