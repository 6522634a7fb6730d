#!/usr/bin/env bash
# The smoother's update + covariances at N = 30 visible, window 10 (bench.latency, 60 frames,
# one thread), for an earlier commit and the working tree, side by side, 3 interleaved rounds.
# Usage: scripts/bench_update_pair.sh OLD_COMMIT
set -euo pipefail
cd "$(dirname "$0")/.."
new=$(pwd)
old=$(mktemp -d)/old
git worktree add -q "$old" "$1"
trap 'git worktree remove --force "$old"' EXIT
for r in 1 2 3; do
  for label in old new; do
    tree=$old
    [ "$label" = new ] && tree=$new
    (cd "$tree" && python - "$tree" "$label" "$r" <<'PY'
import sys

sys.path.insert(0, ".")
import torch

import hybrid_vb
from hybrid_vb.bench import latency
from hybrid_vb.smooth import Estimator

tree, label, r = sys.argv[1:]
assert hybrid_vb.__file__.startswith(tree), hybrid_vb.__file__
torch.set_num_threads(1)
med, p95 = latency(Estimator(None), 30, 10, 60)["update_plus_cov_ms"]
print(f"round {r} {label}: update + cov {med:.2f} ms median, {p95:.2f} ms p95")
PY
    )
  done
done
