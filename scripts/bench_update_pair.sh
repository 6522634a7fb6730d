#!/usr/bin/env bash
# The smoother's update + covariances at N = 30 visible, window 10 (bench.latency, 60 frames,
# one thread), for an earlier commit and the working tree, side by side, ROUNDS interleaved rounds
# (default 3); at the end the median and the minimum of each tree's round medians, and new / old.
# Usage: [ROUNDS=K] scripts/bench_update_pair.sh OLD_COMMIT
set -euo pipefail
cd "$(dirname "$0")/.."
new=$(pwd)
old=$(mktemp -d)/old
git worktree add -q "$old" "$1"
log=$(mktemp)
trap 'git worktree remove --force "$old"; rm -f "$log"' EXIT
for r in $(seq 1 "${ROUNDS:-3}"); do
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
    ) | tee -a "$log"
  done
done
python - "$log" <<'PY'
import statistics
import sys

med = {"old": [], "new": []}
for line in open(sys.argv[1]):
    words = line.split()
    med[words[2].rstrip(":")].append(float(words[6]))
for stat in (statistics.median, min):
    o, n = stat(med["old"]), stat(med["new"])
    print(f"{stat.__name__} of the round medians: old {o:.2f} ms, new {n:.2f} ms, new / old x{n / o:.3f}")
PY
