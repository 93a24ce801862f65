#!/usr/bin/env bash
# Fuzzes every parser of hostile input with libFuzzer under ASan+UBSan (docs/reliability.md).
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]     default 60 s, every target
#
# Builds the harnesses with Debian's clang in build-fuzz/ (separate from the GCC build), seeds each target's
# working corpus from fuzz/corpus/<target>/ and the seed folders (configs/, policies/, tests/data), runs each
# target for the given time on one core, and prints a summary line per target: executions, corpus size and
# whether it found anything. A finding is written to build-fuzz/findings/<target>/; copy it into
# fuzz/corpus/<target>/ with the fix so that `make test` replays it from then on. Exit status 1 on a finding.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_TARGET=${1:-60}
shift || true
TARGETS=("$@")
[ ${#TARGETS[@]} -eq 0 ] && TARGETS=(config safetensors control_request can_frame recording)
BUILD=${FUZZ_BUILD_DIR:-build-fuzz}
JOBS=${JOBS:-2}

need=()
for p in clang-14 libclang-rt-14-dev; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || need+=("$p")
done
if [ ${#need[@]} -gt 0 ]; then
  echo "fuzz: installing ${need[*]}"
  env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}"
fi

# Everything the harnesses link is instrumented for coverage and checked by both sanitizers; UBSan findings
# abort (no recovery) so that libFuzzer records them. Warnings stay warnings: clang's set differs from GCC's.
SAN="-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer"
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DAERO2_WERROR=OFF -DAERO2_BUILD_TESTS=OFF \
  -DAERO2_FUZZ=ON -DCMAKE_C_COMPILER=clang-14 -DCMAKE_CXX_COMPILER=clang++-14 \
  -DCMAKE_CXX_COMPILER_LAUNCHER="$(command -v ccache || true)" \
  -DCMAKE_CXX_FLAGS="$SAN -fsanitize=fuzzer-no-link" -DCMAKE_C_FLAGS="$SAN -fsanitize=fuzzer-no-link" \
  -DCMAKE_EXE_LINKER_FLAGS="$SAN" >/dev/null
build_targets=()
for t in "${TARGETS[@]}"; do build_targets+=("aero2_fuzz_$t"); done
cmake --build "$BUILD" -j"$JOBS" --target "${build_targets[@]}"

seeds_for() {
  case "$1" in
    config) echo configs ;;
    safetensors) echo policies tests/data ;;
    *) ;;
  esac
}

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
status=0
summary=()
for t in "${TARGETS[@]}"; do
  work="$BUILD/corpus/$t"
  findings="$BUILD/findings/$t"
  mkdir -p "$work" "$findings"
  cp -r fuzz/corpus/"$t"/. "$work"/
  for s in $(seeds_for "$t"); do
    find "$s" -maxdepth 1 -type f \( -name '*.yaml' -o -name '*.safetensors' \) -exec cp {} "$work"/ \;
  done
  log="$BUILD/fuzz-$t.log"
  echo "fuzz: $t for ${SECONDS_PER_TARGET} s (log $log)"
  set +e
  "$BUILD/bin/aero2_fuzz_$t" -max_total_time="$SECONDS_PER_TARGET" -timeout=10 -rss_limit_mb=2048 \
    -max_len=65536 -print_final_stats=1 -artifact_prefix="$findings/" "$work" >"$log" 2>&1
  rc=$?
  set -e
  execs=$(grep -oE 'stat::number_of_executed_units: *[0-9]+' "$log" | grep -oE '[0-9]+$' || echo "?")
  units=$(find "$work" -type f | wc -l)
  if [ $rc -ne 0 ]; then
    status=1
    summary+=("$t: FINDING (exit $rc) after $execs executions; see $log and $findings/")
  else
    summary+=("$t: ${SECONDS_PER_TARGET} s, $execs executions, corpus $units inputs, no finding")
  fi
done
printf 'fuzz: %s\n' "${summary[@]}"
exit $status
