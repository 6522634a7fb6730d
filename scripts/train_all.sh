#!/usr/bin/env bash
# Train every shipped model (the checkpoints in hybrid_vb/checkpoints/), two at a time, one
# thread each, on this 2-core machine, replacing them (--overwrite). Logs go to runs/logs/.
# Usage: scripts/train_all.sh [GROUP]
# GROUP: main (ViewBirdiformer-I, noisy and ideal), default (all scenes), cross, transmotion,
# ablation, all (default), rollout (the shipped rollout model: vb_i_all_noisy.pt fine-tuned on
# its own rollouts; run after default)
set -euo pipefail
cd "$(dirname "$0")/.."
[ -f .venv/bin/activate ] && . .venv/bin/activate
CK=hybrid_vb/checkpoints
mkdir -p runs/logs "$CK"
group=${1:-all}
jobs=()
add() { jobs+=("$*"); }
if [[ $group == default || $group == all ]]; then
  add "--scene all --split intra --condition noisy --minutes 18 --out $CK/vb_i_all_noisy.pt"
fi
if [[ $group == main || $group == all ]]; then
  for s in hotel eth students; do
    add "--scene $s --split intra --condition noisy --out $CK/vb_i_${s}_noisy.pt"
    add "--scene $s --split intra --condition ideal --out $CK/vb_i_${s}_ideal.pt"
  done
fi
if [[ $group == cross || $group == all ]]; then
  for s in hotel eth students; do
    add "--scene $s --split cross --condition noisy --out $CK/vb_c_${s}_noisy.pt"
  done
fi
if [[ $group == transmotion || $group == all ]]; then
  for s in hotel eth students; do
    add "--model transmotion --scene $s --split intra --condition noisy --out $CK/tm_i_${s}_noisy.pt"
    add "--model transmotion --scene $s --split cross --condition noisy --out $CK/tm_c_${s}_noisy.pt"
  done
fi
if [[ $group == ablation || $group == all ]]; then
  for s in hotel eth students; do
    add "--no-rel-transform --scene $s --split intra --condition noisy --out $CK/abl_norel_${s}_noisy.pt"
    add "--no-reproj-loss --scene $s --split intra --condition noisy --out $CK/abl_noreproj_${s}_noisy.pt"
  done
fi
if [[ $group == rollout ]]; then
  add "--scene all --split intra --condition noisy --init $CK/vb_i_all_noisy.pt --bptt 12 \
--bptt-batch 16 --bptt-refresh 200 --cameras 8 --lr 3e-4 --select rollout --minutes 30 \
--eval-every 200 --out $CK/vb_r_all_noisy.pt"
fi
printf '%s\n' "${jobs[@]}" | xargs -P 2 -I{} sh -c \
  'name=$(echo "{}" | sed "s/.*--out [^ ]*\/\([^ ]*\)\.pt.*/\1/"); python -m hybrid_vb.train {} --quiet --overwrite > runs/logs/$name.log 2>&1; echo "done $name: $(tail -1 runs/logs/$name.log)"'
