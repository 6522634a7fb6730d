#!/usr/bin/env bash
# Issue "Odometry fusion" acceptance check: held-out test parts, noisy, each scene rendered with
# its own random camera (height 0.8-2.2 m, HFOV 60-130 deg, one of four image sizes), odometry
# simulated with a seed val never used (val used 11). The default draw (cameras [2026, i],
# readings 777) has since decided settings (docs/RESULTS.md, "What the held-out scenes
# decided"): for a check that chooses nothing pass fresh CAMERA_SEED and ODOMETRY_SEED. The main job prints network alone / odometry alone / refine-on without and
# with odometry; --json keeps them.
# Usage: scripts/odometry_check.sh KIND [OUT_DIR] [EVERY] [SCENES...]   (KIND: wheel | gyro)
# CHECKPOINT=CKPT runs smooth with that model instead of its default; ESTIMATE=online (or
# smoothed) another estimate than smooth's default batch. PAIRED=1 also writes the
# estimate without the odometry (`smooth --odometry off`) to OUT/SCENE/res_off, for paired
# intervals: python scripts/compare_refined.py OUT/SCENE/res OUT/SCENE/res_off OUT/SCENE/seq
# CAMERA_SEED=S draws the cameras from [S, i] (default 2026), ODOMETRY_SEED=K simulates the
# readings with K (default 777): a fresh draw for a question these have answered. OFFSET=K
# takes the files numbered K modulo EVERY (default 0); JOBS=N runs smooth with --jobs N.
# ODOMETRY_PARAMS=NAME=VALUE,... simulates another sensor (data build --odometry-params).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -f .venv/bin/activate ] && . .venv/bin/activate
kind=$1
out=${2:-runs/odometry_$kind}
every=${3:-1}
shift 3 || true
scenes=${*:-zara1 zara2 zara3 students001 uni_examples}
i=0
for s in $scenes; do
  i=$((i + 1))
  read -r w h fov ch < <(python scripts/random_camera.py "${CAMERA_SEED:-2026}" "$i")
  echo "== $s: camera ${w}x${h}, ${fov} deg, ${ch} m; $kind odometry (seed ${ODOMETRY_SEED:-777}) =="
  python -m hybrid_vb.data build --scene "$s" --condition noisy --split intra --part test \
    --image-size "$w" "$h" --fov "$fov" --camera-height "$ch" --odometry "$kind" \
    --odometry-seed "${ODOMETRY_SEED:-777}" ${ODOMETRY_PARAMS:+--odometry-params "$ODOMETRY_PARAMS"} \
    --out "$out/$s/all" --quiet > /dev/null
  mkdir -p "$out/$s/seq"
  ls "$out/$s/all"/*.npz | awk "NR % $every == ${OFFSET:-0}" | xargs -I{} cp {} "$out/$s/seq/"
  python -m hybrid_vb.smooth ${CHECKPOINT:+--checkpoint "$CHECKPOINT"} ${ESTIMATE:+--estimate "$ESTIMATE"} "$out/$s/seq" --jobs "${JOBS:-1}" --out "$out/$s/res" --json "$out/$s/table.json" \
    2>/dev/null | grep -v "^wrote"
  if [ "${PAIRED:-0}" = 1 ]; then
    python -m hybrid_vb.smooth ${CHECKPOINT:+--checkpoint "$CHECKPOINT"} ${ESTIMATE:+--estimate "$ESTIMATE"} "$out/$s/seq" --jobs "${JOBS:-1}" --odometry off \
      --out "$out/$s/res_off" --quiet > /dev/null
  fi
done
