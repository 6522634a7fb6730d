#!/usr/bin/env bash
# Held-out check of batch_drift="walk" (docs/RESULTS.md, "The drift held in the graph as a
# walking velocity"): a copy of the shipped checkpoint with the walk set as chosen on val
# (prior 0.1, walk 0.05 m per step, the speed prior out of the covariance graph), run as
# `smooth`'s default (the batch) on the 503 files of scripts/batch_check.sh (OUT must hold
# them: run that first) and on the 250 gyro files of `scripts/odometry_check.sh gyro GYRO_OUT 4`
# (GYRO_OUT must hold them: run that first), scored per scene by `python -m hybrid_vb.score`.
# Estimates are the shipped batch's; only the covariances differ.
# Usage: scripts/walk_check.sh [OUT] [GYRO_OUT] [JOBS]   (about 40 + 25 min on 2 cores)
# WALK="SIGMA WALK CLOCK [FLOOR]" sets other walk settings (default "0.1 0.05 steps", the
# session-10 choice; e.g. WALK="2 1.5 network", or WALK="1.5 1 network 0.03": the network's
# clock with a floor in m per step); each setting has its own checkpoint and result folders.
# GYRO_OUT "-" skips the gyro files.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -f .venv/bin/activate ] && . .venv/bin/activate
out=${1:-runs/batch_check}
gyro=${2:-runs/odometry_gyro_m}
jobs=${3:-2}
scenes="zara1 zara2 zara3 students001 uni_examples"
[ -d "$out/all" ] || { echo "$out/all is missing: run scripts/batch_check.sh $out 2 first" >&2; exit 2; }
read -r wsig wwalk wclock wfloor <<< "${WALK:-0.1 0.05 steps}"
tag=walk
[ "${WALK:-0.1 0.05 steps}" = "0.1 0.05 steps" ] || tag="walk_${wsig}_${wwalk}_${wclock}"
[ -z "$wfloor" ] || tag="${tag}_${wfloor}"
ckpt=$out/vb_r_$tag.pt  # kept, so that a rerun's --skip-existing finds its results
if [ ! -f "$ckpt" ]; then
  cp hybrid_vb/checkpoints/vb_r_all_noisy.pt "$ckpt.tmp"
  why="val seeds 7 and 8, 16 random cameras each (docs/RESULTS.md); held-out check"
  python scripts/scale_calibration.py "$ckpt.tmp" batch_drift_sigma "$wsig" --set --batch-drift walk --why "$why"
  python scripts/scale_calibration.py "$ckpt.tmp" batch_drift_walk "$wwalk" --set \
    --walk-clock "$wclock" --why "$why"
  python scripts/scale_calibration.py "$ckpt.tmp" batch_drift_speed_scale 1000 --set --why "$why"
  [ -z "$wfloor" ] || python scripts/scale_calibration.py "$ckpt.tmp" batch_drift_walk_floor \
    "$wfloor" --set --why "$why"
  mv "$ckpt.tmp" "$ckpt"
fi
python -m hybrid_vb.smooth "$out/all" --checkpoint "$ckpt" --out "$out/res_batch_$tag" \
  --jobs "$jobs" --quiet --skip-existing
for s in $scenes all; do
  dir="$out/$s/seq"
  [ "$s" = all ] && dir="$out/all"
  echo "== $tag, $s =="
  python -m hybrid_vb.score "$dir" "$out/res_batch_$tag" --json "$out/score_${tag}_$s.json"
done
[ "$gyro" = - ] && exit 0
for s in $scenes; do
  [ -d "$gyro/$s/seq" ] || { echo "$gyro/$s/seq is missing: run scripts/odometry_check.sh gyro $gyro 4 first" >&2; exit 2; }
done
for s in $scenes; do
  python -m hybrid_vb.smooth "$gyro/$s/seq" --checkpoint "$ckpt" --out "$gyro/$s/res_$tag" \
    --jobs "$jobs" --quiet --skip-existing
  echo "== $tag, gyro, $s =="
  python -m hybrid_vb.score "$gyro/$s/seq" "$gyro/$s/res_$tag"
done
mkdir -p "$gyro/all_seq" "$gyro/all_res_$tag"  # the gyro files pooled: links to the scenes'
for s in $scenes; do
  ln -sf "$(realpath "$gyro/$s/seq")"/*.npz "$gyro/all_seq/"
  ln -sf "$(realpath "$gyro/$s/res_$tag")"/*.npz "$gyro/all_res_$tag/"
done
echo "== $tag, gyro, all =="
python -m hybrid_vb.score "$gyro/all_seq" "$gyro/all_res_$tag"
