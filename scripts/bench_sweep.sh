#!/usr/bin/env bash
# Benchmark: wall time of a whole sweep with `aero2-sweep run --jobs 1` and `--jobs 2`, each into a fresh
# folder, REPEATS times alternating; prints the median of each and the ratio of the medians (docs/sweeps.md,
# "Benchmark"; wanted: ratio <= 0.6 on an idle 2-core machine). Also prints the load average before and after,
# since on a shared machine the ratio measures the share of the CPU the sweep got as much as its parallelism.
# Usage: scripts/bench_sweep.sh [SWEEP] [REPEATS] [BUILD_DIR]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
sweep=${1:-$root/tests/sweep/small.yaml}
repeats=${2:-3}
build=${3:-$root/build}
bin="$build/bin/aero2-sweep"
[ -x "$bin" ] || { echo "bench_sweep: $bin not found (build first)" >&2; exit 1; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
echo "bench_sweep: $sweep, $repeats runs each, $(nproc) CPUs, load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
declare -A times
for r in $(seq "$repeats"); do
  for jobs in 1 2; do
    rm -rf "$out/j$jobs"
    t=$("$bin" run "$sweep" --out "$out/j$jobs" --jobs "$jobs" 2>&1 | sed -n 's/.*wall time \([0-9.]*\) s with --jobs.*/\1/p')
    echo "bench_sweep: run $r --jobs $jobs: $t s"
    times[$jobs]+="$t "
  done
done
median() { printf '%s\n' $1 | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
m1=$(median "${times[1]}")
m2=$(median "${times[2]}")
echo "bench_sweep: median --jobs 1 ${m1} s, --jobs 2 ${m2} s, ratio $(awk -v a="$m2" -v b="$m1" 'BEGIN {printf "%.2f", a / b}')"
echo "bench_sweep: load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
