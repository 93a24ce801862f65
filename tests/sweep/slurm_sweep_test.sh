#!/usr/bin/env bash
# The Slurm path of aero2-sweep on a real single-node cluster (scripts/slurm-local.sh): each SWEEP is
# submitted with the generated job-array script and its dependent merge, waited for, and its merged table
# and figures compared byte for byte with the same sweep run by `aero2-sweep run --jobs 2`. A daemon that
# does not start, a job that fails or a timeout fails the test with the reason (never a silent skip). The
# sweeps run one after the other on the one cluster; by default the evaluation sweep tests/sweep/small.yaml
# and the training sweep tests/sweep/train-small.yaml.
#
#   slurm_sweep_test.sh BIN_DIR SOURCE_DIR [SWEEP...]
set -euo pipefail
bin=$1
src=$2
shift 2
sweeps=("$@")
[ ${#sweeps[@]} -gt 0 ] || sweeps=("$src/tests/sweep/small.yaml" "$src/tests/sweep/train-small.yaml")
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

for sweep in "${sweeps[@]}"; do
  name=$(basename "$sweep" .yaml)
  start=$(date +%s)
  ids=$("$bin/aero2-sweep" slurm "$sweep" --out "$work/$name-slurm" --max-parallel 2 --submit | tail -n 2) ||
    fail "aero2-sweep slurm --submit failed: $(cat "$work/$name-slurm/slurm/submit.log" 2>/dev/null)"
  array=$(echo "$ids" | head -n 1)
  merge=$(echo "$ids" | tail -n 1)
  [[ "$array" =~ ^[0-9]+$ && "$merge" =~ ^[0-9]+$ ]] || fail "no job ids from the submission: '$ids'"
  echo "slurm_sweep_test: $name: array job $array, merge job $merge (afterok)"

  # The merge runs only after every array task succeeded; a failed task leaves it pending forever
  # (DependencyNeverSatisfied), which is a failure here.
  state=
  for _ in $(seq 1200); do
    state=$(scontrol show job "$merge" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -n 1)
    reason=$(scontrol show job "$merge" 2>/dev/null | sed -n 's/.*Reason=\([A-Za-z_]*\).*/\1/p' | head -n 1)
    case "$state" in
      COMPLETED) break ;;
      FAILED | CANCELLED | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY | BOOT_FAIL | DEADLINE)
        fail "the merge job ended $state: $(cat "$work/$name-slurm/slurm/merge.out" 2>/dev/null)" ;;
    esac
    if [ "$reason" = DependencyNeverSatisfied ]; then
      scontrol show job "$array" | grep -E "JobId|JobState|ExitCode" >&2 || true
      tail -n 5 "$work"/$name-slurm/slurm/task-*.out >&2 || true
      fail "an array task failed, so the merge can never run"
    fi
    sleep 0.5
  done
  [ "$state" = COMPLETED ] || fail "the merge job did not complete within 600 s (state '$state')"
  echo "slurm_sweep_test: $name: Slurm path done in $(($(date +%s) - start)) s"

  start=$(date +%s)
  "$bin/aero2-sweep" run "$sweep" --out "$work/$name-local" --jobs 2 || fail "aero2-sweep run --jobs 2 failed"
  echo "slurm_sweep_test: $name: local path done in $(($(date +%s) - start)) s"

  compared=0
  for f in merged.csv merged.md "$work"/$name-local/*.png "$work"/$name-local/*.svg; do
    file=$(basename "$f")
    cmp "$work/$name-local/$file" "$work/$name-slurm/$file" || fail "$name: $file differs between run --jobs 2 and the Slurm path"
    compared=$((compared + 1))
  done
  # A training sweep's policies too: the same bytes whichever node trained them.
  for f in "$work/$name-local"/tasks/*/policy.safetensors; do
    [ -e "$f" ] || continue
    task=$(basename "$(dirname "$f")")
    cmp "$f" "$work/$name-slurm/tasks/$task/policy.safetensors" || fail "$name: $task's policy differs"
    compared=$((compared + 1))
  done
  [ "$compared" -ge 4 ] || fail "only $compared files to compare"
  rows=$(($(wc -l <"$work/$name-local/merged.csv") - 1))
  echo "slurm_sweep_test: $name: $compared files identical ($rows rows)"
done
