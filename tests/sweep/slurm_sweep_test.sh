#!/usr/bin/env bash
# The Slurm path of aero2-sweep on a real single-node cluster (scripts/slurm-local.sh): the sweep SWEEP is
# submitted with the generated job-array script and its dependent merge, waited for, and its merged table
# and figures compared byte for byte with the same sweep run by `aero2-sweep run --jobs 2`. A daemon that
# does not start, a job that fails or a timeout fails the test with the reason (never a silent skip).
#
#   slurm_sweep_test.sh BIN_DIR SOURCE_DIR [SWEEP]
set -euo pipefail
bin=$1
src=$2
sweep=${3:-$src/tests/sweep/small.yaml}
work=$(mktemp -d /tmp/aero2-slurm-test-XXXXXX)
cluster=$work/cluster
# Not the default port of scripts/slurm-local.sh, so that a cluster someone keeps running does not clash.
export AERO2_SLURM_PORT=${AERO2_SLURM_PORT:-16837}

fail() {
  echo "slurm_sweep_test: FAIL: $*" >&2
  exit 1
}
cleanup() {
  bash "$src/scripts/slurm-local.sh" down "$cluster" || true
  rm -rf "$work"
}
trap cleanup EXIT

env_line=$(bash "$src/scripts/slurm-local.sh" up "$cluster") || fail "the single-node cluster did not start (above)"
eval "$env_line"
echo "slurm_sweep_test: cluster up ($SLURM_CONF)"

start=$(date +%s)
ids=$("$bin/aero2-sweep" slurm "$sweep" --out "$work/slurm" --max-parallel 2 --submit | tail -n 2) ||
  fail "aero2-sweep slurm --submit failed: $(cat "$work/slurm/slurm/submit.log" 2>/dev/null)"
array=$(echo "$ids" | head -n 1)
merge=$(echo "$ids" | tail -n 1)
[[ "$array" =~ ^[0-9]+$ && "$merge" =~ ^[0-9]+$ ]] || fail "no job ids from the submission: '$ids'"
echo "slurm_sweep_test: array job $array, merge job $merge (afterok)"

# The merge runs only after every array task succeeded; a failed task leaves it pending forever
# (DependencyNeverSatisfied), which is a failure here.
state=
for _ in $(seq 1200); do
  state=$(scontrol show job "$merge" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -n 1)
  reason=$(scontrol show job "$merge" 2>/dev/null | sed -n 's/.*Reason=\([A-Za-z_]*\).*/\1/p' | head -n 1)
  case "$state" in
    COMPLETED) break ;;
    FAILED | CANCELLED | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY | BOOT_FAIL | DEADLINE)
      fail "the merge job ended $state: $(cat "$work/slurm/slurm/merge.out" 2>/dev/null)" ;;
  esac
  if [ "$reason" = DependencyNeverSatisfied ]; then
    scontrol show job "$array" | grep -E "JobId|JobState|ExitCode" >&2 || true
    tail -n 5 "$work"/slurm/slurm/task-*.out >&2 || true
    fail "an array task failed, so the merge can never run"
  fi
  sleep 0.5
done
[ "$state" = COMPLETED ] || fail "the merge job did not complete within 600 s (state '$state')"
echo "slurm_sweep_test: Slurm path done in $(($(date +%s) - start)) s"

start=$(date +%s)
"$bin/aero2-sweep" run "$sweep" --out "$work/local" --jobs 2 || fail "aero2-sweep run --jobs 2 failed"
echo "slurm_sweep_test: local path done in $(($(date +%s) - start)) s"

compared=0
for f in merged.csv merged.md "$work"/local/*.png "$work"/local/*.svg; do
  name=$(basename "$f")
  cmp "$work/local/$name" "$work/slurm/$name" || fail "$name differs between run --jobs 2 and the Slurm path"
  compared=$((compared + 1))
done
[ "$compared" -ge 4 ] || fail "only $compared files to compare"
rows=$(($(wc -l <"$work/local/merged.csv") - 1))
echo "slurm_sweep_test: $compared files identical ($rows rows)"
