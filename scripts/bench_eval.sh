#!/usr/bin/env bash
# Benchmark: wall time of the whole evaluation protocol (80-s run + 8 × 70-s steps = 640 s of plant time) for
# one controller on the default simulated plant. Repeats the run and reports the median and the max, with one
# and with two worker threads. Usage: scripts/bench_eval.sh [CONTROLLER] [REPEATS] [BUILD_DIR]
set -euo pipefail
controller=${1:-lqi}
repeats=${2:-7}
build=${3:-build}
root=$(cd "$(dirname "$0")/.." && pwd)
eval_bin="$build/bin/aero2-eval"
[ -x "$eval_bin" ] || { echo "bench_eval: $eval_bin not found (run make build first)" >&2; exit 1; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for threads in 1 2; do
  times=()
  for _ in $(seq "$repeats"); do
    t=$("$eval_bin" --config "$root/configs/sim.yaml" --controller "$controller" --out "$out" --no-csv --no-figures \
        --threads "$threads" | sed -n 's/^protocol wall time \([0-9.]*\) s.*/\1/p')
    times+=("$t")
  done
  sorted=$(printf '%s\n' "${times[@]}" | sort -g)
  median=$(echo "$sorted" | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}')
  max=$(echo "$sorted" | tail -n 1)
  echo "controller=$controller threads=$threads runs=$repeats median_s=$median max_s=$max"
done
