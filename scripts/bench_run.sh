#!/usr/bin/env bash
# Benchmark: wall time of `make run`'s evaluation (every configured controller, the whole protocol, the
# report with CSVs and figures) — the command of the Makefile's run target, without the build step. Repeats
# it and prints the median and the max, for each --runs-in mode asked for, with the load average before.
# Usage: scripts/bench_run.sh [REPEATS] [BUILD_DIR] [MODES]   (MODES default "auto process"; auto is what `make run` uses)
set -euo pipefail
repeats=${1:-3}
build=${2:-build}
modes=${3:-auto process}
root=$(cd "$(dirname "$0")/.." && pwd)
eval_bin="$build/bin/aero2-eval"
[ -x "$eval_bin" ] || { echo "bench_run: $eval_bin not found (run make build first)" >&2; exit 1; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
echo "bench_run: $(nproc) cores; load before: $(cut -d' ' -f1-3 /proc/loadavg)"
for mode in $modes; do
  times=()
  for _ in $(seq "$repeats"); do
    start=$(date +%s.%N)
    "$eval_bin" --config "$root/configs/sim.yaml" --controller all --out "$out" --runs-in "$mode" --quiet >/dev/null
    end=$(date +%s.%N)
    times+=("$(awk -v a="$start" -v b="$end" 'BEGIN {print b - a}')")
  done
  sorted=$(printf '%s\n' "${times[@]}" | sort -g)
  median=$(echo "$sorted" | awk '{a[NR]=$1} END {printf "%.2f", a[int((NR+1)/2)]}')
  max=$(echo "$sorted" | tail -n 1 | awk '{printf "%.2f", $1}')
  echo "make-run runs-in=$mode runs=$repeats median_s=$median max_s=$max (load after: $(cut -d' ' -f1-3 /proc/loadavg))"
done
