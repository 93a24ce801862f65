#!/usr/bin/env bash
# Benchmark: wall time of the whole evaluation protocol (80-s run + 8 × 70-s steps = 640 s of plant time) for
# one controller on the default simulated plant, and the controller's compute per update (p99 and max over
# every update of the protocol, from summary.json) and its fallbacks. Repeats the run and reports medians and
# maxima, with one and with two worker threads (runs in this process: --runs-in thread).
# Usage: scripts/bench_eval.sh [CONTROLLER] [REPEATS] [BUILD_DIR]
set -euo pipefail
controller=${1:-lqi}
repeats=${2:-7}
build=${3:-build}
root=$(cd "$(dirname "$0")/.." && pwd)
eval_bin="$build/bin/aero2-eval"
[ -x "$eval_bin" ] || { echo "bench_eval: $eval_bin not found (run make build first)" >&2; exit 1; }
command -v jq >/dev/null || { echo "bench_eval: jq not found (scripts/install-deps.sh installs it)" >&2; exit 1; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
median() { sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
echo "bench_eval: load before: $(cut -d' ' -f1-3 /proc/loadavg)"
for threads in 1 2; do
  times=() p99=() max=() fallbacks=0
  for _ in $(seq "$repeats"); do
    t=$("$eval_bin" --config "$root/configs/sim.yaml" --controller "$controller" --out "$out" --no-csv --no-figures \
        --runs-in thread --threads "$threads" --quiet | sed -n 's/^protocol wall time \([0-9.]*\) s.*/\1/p')
    times+=("$t")
    p99+=("$(jq ".controllers.\"$controller\".compute_time_us.p99" "$out/summary.json")")
    max+=("$(jq ".controllers.\"$controller\".compute_time_us.max" "$out/summary.json")")
    fallbacks=$((fallbacks + $(jq ".controllers.\"$controller\".fallbacks" "$out/summary.json")))
  done
  echo "controller=$controller threads=$threads runs=$repeats median_s=$(printf '%s\n' "${times[@]}" | median)" \
       "max_s=$(printf '%s\n' "${times[@]}" | sort -g | tail -n 1)" \
       "compute_p99_us_median=$(printf '%s\n' "${p99[@]}" | median)" \
       "compute_max_us_max=$(printf '%s\n' "${max[@]}" | sort -g | tail -n 1) fallbacks_total=$fallbacks"
done
