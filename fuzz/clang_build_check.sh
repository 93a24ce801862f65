#!/usr/bin/env bash
# The five libFuzzer harnesses compile and link with Debian's clang, in every `make test` (ctest
# fuzz_harnesses_build_with_clang): the GCC build and the corpus replay (fuzz_replay_*) cannot see code that
# only clang refuses, and issue 30 found `make fuzz` broken that way (clang 14 refused a lambda capturing a
# structured binding, so no harness had been runnable since that file was written).
#
#   fuzz/clang_build_check.sh SOURCE_DIR BUILD_DIR
#
# Kept cheap: a tree of its own (BUILD_DIR) configured like scripts/fuzz.sh but without the sanitizers, at
# -O0 and without debug info, builds only the harness targets and what they link, through ccache with
# CCACHE_BASEDIR=SOURCE_DIR (so a fresh clone at another path hits the cache of earlier runs); then each
# harness runs its corpus once (-runs=0), which shows the libFuzzer binary starts and reads its inputs. The
# sanitizers change no compile error, and scripts/fuzz.sh builds with them for the real runs.
set -euo pipefail
src=$(cd "$1" && pwd)
build=$2
targets=(config safetensors control_request can_frame recording)
for tool in clang-14 clang++-14; do
  if ! command -v "$tool" >/dev/null; then
    echo "clang_build_check: $tool missing (scripts/install-deps.sh installs it)"
    exit 1
  fi
done
launcher=$(command -v ccache || true)
export CCACHE_BASEDIR="$src"
start=$(date +%s%N)
cmake -S "$src" -B "$build" -DCMAKE_BUILD_TYPE=FuzzCheck -DAERO2_WERROR=OFF -DAERO2_BUILD_TESTS=OFF \
  -DAERO2_FUZZ=ON -DCMAKE_C_COMPILER=clang-14 -DCMAKE_CXX_COMPILER=clang++-14 \
  -DCMAKE_CXX_COMPILER_LAUNCHER="$launcher" -DCMAKE_C_COMPILER_LAUNCHER="$launcher" \
  -DCMAKE_CXX_FLAGS="-O0 -fsanitize=fuzzer-no-link" -DCMAKE_C_FLAGS="-O0 -fsanitize=fuzzer-no-link" >/dev/null
build_targets=()
for t in "${targets[@]}"; do build_targets+=("aero2_fuzz_$t"); done
# One job: ctest runs this beside other tests (PROCESSORS 1).
if ! cmake --build "$build" -j1 --target "${build_targets[@]}" >"$build/build.log" 2>&1; then
  grep -E "error|Error" "$build/build.log" | head -40
  echo "clang_build_check: the fuzz harnesses do not build with clang (full log: $build/build.log)"
  exit 1
fi
built=$(date +%s%N)
for t in "${targets[@]}"; do
  if ! "$build/bin/aero2_fuzz_$t" -runs=0 "$src/fuzz/corpus/$t" >"$build/run-$t.log" 2>&1; then
    tail -20 "$build/run-$t.log"
    echo "clang_build_check: aero2_fuzz_$t failed on its corpus (log: $build/run-$t.log)"
    exit 1
  fi
done
end=$(date +%s%N)
echo "clang_build_check: 5 harnesses configured and built with clang-14 in $(((built - start) / 1000000)) ms" \
  "(ccache: ${launcher:-none}), ran their corpora in $(((end - built) / 1000000)) ms"
