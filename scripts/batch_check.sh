#!/usr/bin/env bash
# Issue "Absolute motion" acceptance check: held-out test parts (Zara 1/2/3, Students 001,
# uni_examples), noisy, rollout, each scene rendered with its own random camera drawn from a
# seed never used for anything else ([2027, i]: height 0.8-2.2 m, HFOV 60-130 deg, one of four
# image sizes). The main job runs twice on the same files, --estimate online (the live API's)
# and --estimate batch (smooth's default for a file); `python -m hybrid_vb.score` scores the written files per scene and pooled
# (refined against the network alone of the same run, with 95 % paired bootstrap intervals) and,
# with BASELINE=CKPT, also against that checkpoint's network alone on the same files (`smooth
# --refine off --checkpoint CKPT`, `score --baseline`): the issue's "today's refine-off" when
# CKPT is the previous default, hybrid_vb/checkpoints/vb_i_all_noisy.pt.
# Usage: [BASELINE=CKPT] scripts/batch_check.sh [OUT_DIR] [EVERY] [JOBS]
# CHECKPOINT=CKPT runs smooth with that model instead of its default. CAMERA_SEED=S draws the
# five cameras from [S, i] instead (a fresh draw for a question these cameras have answered);
# KINDS="batch" runs only the default estimate. RESUME=1 keeps the results already written by
# an interrupted run of the same checkpoint (`smooth --skip-existing`). OFFSET=K takes the
# sequences numbered K modulo EVERY instead of 0 (OFFSET=1 with EVERY=2: the other half).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -f .venv/bin/activate ] && . .venv/bin/activate
out=${1:-runs/batch_check}
every=${2:-1}
jobs=${3:-2}
scenes="zara1 zara2 zara3 students001 uni_examples"
mkdir -p "$out/all"
i=0
for s in $scenes; do
  i=$((i + 1))
  read -r w h fov ch < <(python scripts/random_camera.py "${CAMERA_SEED:-2027}" "$i")
  echo "== $s: camera ${w}x${h}, ${fov} deg, ${ch} m ==" | tee "$out/$s.camera"
  python -m hybrid_vb.data build --scene "$s" --condition noisy --split intra --part test \
    --image-size "$w" "$h" --fov "$fov" --camera-height "$ch" --out "$out/$s/built" \
    --quiet > /dev/null
  mkdir -p "$out/$s/seq"
  ls "$out/$s/built"/*.npz | awk "NR % $every == ${OFFSET:-0}" | while read -r f; do
    ln -sf "$(realpath "$f")" "$out/$s/seq/${s}_$(basename "$f")"
    ln -sf "$(realpath "$f")" "$out/all/${s}_$(basename "$f")"
  done
done
base=()
if [ -n "${BASELINE:-}" ]; then
  # an older model may fail on some files (smooth says which and exits 2 after writing the
  # others): then every table is scored on the files both runs have (score --common)
  if ! python -m hybrid_vb.smooth "$out/all" --out "$out/res_baseline" --refine off \
    --checkpoint "$BASELINE" --jobs "$jobs" --quiet --skip-existing; then
    echo "baseline: $BASELINE failed on some files (above); scoring the files both have"
  fi
  base=(--baseline "$out/res_baseline" --common)
  echo "baseline: $BASELINE alone (refine off)"
fi
for kind in ${KINDS:-online batch}; do
  python -m hybrid_vb.smooth ${CHECKPOINT:+--checkpoint "$CHECKPOINT"} "$out/all" --out "$out/res_$kind" --estimate "$kind" \
    --jobs "$jobs" --quiet ${RESUME:+--skip-existing}
  for s in $scenes all; do
    dir="$out/$s/seq"
    [ "$s" = all ] && dir="$out/all"
    echo "== $kind, $s ($(ls "$dir" | wc -l) sequences) =="
    python -m hybrid_vb.score "$dir" "$out/res_$kind" "${base[@]}" \
      --json "$out/score_${kind}_$s.json"
  done
done
