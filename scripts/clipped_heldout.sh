#!/usr/bin/env bash
# Held-out check of a cut box made whole (docs/RESULTS.md, "A box the bottom border cut, made
# whole"): the five held-out scenes' test parts, each with its own random camera drawn from
# [SEED, i] (as scripts/batch_check.sh draws them), every EVERY-th file, noisy; every box
# clipped to the image as a detector's; what `smooth FILE` runs with the cut box as it is and
# made whole (scripts/val_clipped.py), per scene, then pooled.
# Usage: scripts/clipped_heldout.sh [OUT_DIR] [SEED] [EVERY] [JOBS]
set -euo pipefail
cd "$(dirname "$0")/.."
[ -f .venv/bin/activate ] && . .venv/bin/activate
out=${1:-runs/clipped_heldout}
seed=${2:-2061}
every=${3:-4}
jobs=${4:-2}
scenes="zara1 zara2 zara3 students001 uni_examples"
i=0
for s in $scenes; do
  i=$((i + 1))
  read -r w h fov ch < <(python scripts/random_camera.py "$seed" "$i")
  echo "== $s: camera ${w}x${h}, ${fov} deg, ${ch} m =="
  python -m hybrid_vb.data build --scene "$s" --condition noisy --split intra --part test \
    --image-size "$w" "$h" --fov "$fov" --camera-height "$ch" --out "$out/$s/built" \
    --quiet > /dev/null
  mkdir -p "$out/$s/seq"
  ls "$out/$s/built"/*.npz | awk "NR % $every == 0" | while read -r f; do
    ln -sf "$(realpath "$f")" "$out/$s/seq/"
  done
done
for s in $scenes; do
  echo "== $s =="
  python scripts/val_clipped.py --files "$out/$s/seq" --jobs "$jobs" --save "$out/$s.npz" \
    --variants "clipped, as is" "clipped, made whole"
done
echo "== pooled =="
python scripts/val_clipped.py --pooled $(for s in $scenes; do echo "$out/$s.npz"; done)
