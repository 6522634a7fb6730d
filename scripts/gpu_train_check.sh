#!/usr/bin/env bash
# GPU training check (issue "Scale out"; needs a CUDA machine, not run by CI): the same short
# run on the CPU and on the GPU (losses must agree to float rounding: CUDA kernels sum in
# another order), and with two or more GPUs the same run on 2 processes (nccl) against 1.
# Usage: scripts/gpu_train_check.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/gpu_train_check}
mkdir -p "$out"
args=(--scene hotel --split intra --steps 20 --batch 32 --eval-every 10 --max-sequences 12
      --quiet --overwrite)
export OMP_NUM_THREADS=1
python -m hybrid_vb.train "${args[@]}" --out "$out/cpu.pt" --loss-log "$out/cpu.jsonl"
python -m hybrid_vb.train "${args[@]}" --device cuda --out "$out/gpu.pt" \
  --loss-log "$out/gpu.jsonl"
n=$(python -c "import torch; print(torch.cuda.device_count())")
if [ "$n" -ge 2 ]; then
  python -m torch.distributed.run --standalone --nproc_per_node 2 -m hybrid_vb.train \
    "${args[@]}" --device cuda --out "$out/ddp.pt" --loss-log "$out/ddp.jsonl"
fi
python - "$out" <<'PY'
import json
import sys
from pathlib import Path

out = Path(sys.argv[1])


def losses(name):
    return [json.loads(line) for line in (out / f"{name}.jsonl").read_text().splitlines()]


cpu = losses("cpu")
for other in ("gpu", "ddp"):
    if not (out / f"{other}.jsonl").exists():
        print(f"{other}: not run (needs 2 GPUs)" if other == "ddp" else f"{other}: missing")
        continue
    worst = max(abs(a[k] - b[k]) / max(abs(a[k]), 1e-6) for a, b in zip(cpu, losses(other))
                for k in a if k != "step")
    print(f"{other} vs cpu: {len(cpu)} steps, largest relative loss difference {worst:.2e}")
PY
