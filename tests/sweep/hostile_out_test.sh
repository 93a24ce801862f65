#!/usr/bin/env bash
# The generated Slurm scripts with a hostile --out (issue 30 case 7): `aero2-sweep slurm --submit` under a
# stub `sbatch` first on PATH. The stub reads the #SBATCH lines the way sbatch does (quotes stripped,
# backslashes honoured, an unquoted # ends the line: Python's shlex in POSIX mode with comments), records
# them, and runs the array script's body for task 0 as a node would, its output where --output says. The
# folder holds a quote, a double quote, $(…), `…`, ;, #, %j and a backslash: nothing of it may run, the task
# must run in that folder, and --output, --time and an --sbatch value must reach sbatch as given. Then a
# newline in --out, --time or --sbatch must be refused (exit 2) before anything is written.
#
#   hostile_out_test.sh BIN_DIR SOURCE_DIR
set -euo pipefail
bin=$1
src=$2
work=$(mktemp -d /tmp/aero2-hostile-out-XXXXXX)
trap 'rm -rf "$work"' EXIT
fail() {
  echo "hostile_out_test: FAIL: $*" >&2
  exit 1
}

mkdir "$work/stub"
cat >"$work/stub/sbatch" <<'STUB'
#!/usr/bin/python3
"""A stand-in for sbatch: records the #SBATCH options as sbatch parses them and runs an array's task 0."""
import json, os, shlex, subprocess, sys

script = sys.argv[-1]
options = []
with open(script) as f:
    lines = f.read().split("\n")
for line in lines[1:]:
    if line.startswith("#SBATCH"):
        options += shlex.split(line[len("#SBATCH"):], comments=True, posix=True)
    elif not line.startswith("#"):
        break  # sbatch reads #SBATCH lines up to the first command
record = {"argv": sys.argv[1:], "options": options}
values = dict(o.split("=", 1) for o in options if "=" in o)
if "--array" in values:
    # %a is the array index, %% a percent sign (sbatch(1), filename pattern).
    output = values["--output"].replace("%%", "\0").replace("%a", "0").replace("\0", "%")
    with open(output, "w") as out:
        record["task_rc"] = subprocess.run(["bash", script], env=dict(os.environ, SLURM_ARRAY_TASK_ID="0"),
                                           stdout=out, stderr=subprocess.STDOUT).returncode
    record["task_output"] = output
with open(os.environ["STUB_SBATCH_LOG"], "a") as f:
    f.write(json.dumps(record) + "\n")
print("4243" if any(a.startswith("--dependency") for a in sys.argv) else "4242")
STUB
chmod +x "$work/stub/sbatch"

# shellcheck disable=SC2016  # the $(…) and `…` are meant literally: they must never run
out="$work/out a'b\"c \$(touch $work/pwned1) \`touch $work/pwned2\`; touch $work/pwned3 #d %j \\e"
comment="--comment=it's #1 \$(touch $work/pwned4)"
export STUB_SBATCH_LOG=$work/sbatch.log
PATH="$work/stub:$PATH" "$bin/aero2-sweep" slurm "$src/tests/sweep/small.yaml" --out "$out" \
  --eval "$bin/aero2-eval" --time 0-00:30:00 --sbatch "$comment" --sbatch --exclusive --submit \
  >"$work/slurm.log" 2>&1 || fail "aero2-sweep slurm --submit: $(cat "$work/slurm.log")"

ls "$work"/pwned* >/dev/null 2>&1 && fail "a command in --out or --sbatch ran: $(ls "$work"/pwned*)"
[ -f "$out/tasks/task-0000/status.json" ] ||
  fail "task 0 did not finish in the hostile folder: $(cat "$out/slurm/task-0.out" 2>/dev/null)"
OUT=$out COMMENT=$comment /usr/bin/python3 - <<'CHECK' || fail "sbatch did not get the options as given"
import json, os, sys
out, comment = os.environ["OUT"], os.environ["COMMENT"]
records = [json.loads(l) for l in open(os.environ["STUB_SBATCH_LOG"])]
assert len(records) == 2, records
array, merge = records
want = ["--job-name=aero2-sweep", "--array=0-3", "--ntasks=1", "--cpus-per-task=1", "--time=0-00:30:00",
        "--output=" + out.replace("%", "%%") + "/slurm/task-%a.out", comment, "--exclusive"]
assert array["options"] == want, (array["options"], want)
assert array["task_rc"] == 0 and array["task_output"] == out + "/slurm/task-0.out", array
assert merge["options"][-3:] == ["--output=" + out.replace("%", "%%") + "/slurm/merge.out", comment,
                                 "--exclusive"], merge["options"]
assert merge["argv"][1] == "--dependency=afterok:4242", merge["argv"]
print("hostile_out_test: sbatch got", len(array["options"]), "options as given; task 0 ran in the folder")
CHECK

# A line break in --out, --time or --sbatch: refused with exit 2, nothing written.
nl=$'\n'
refused() {
  local what=$1
  shift
  local rc=0
  PATH="$work/stub:$PATH" "$bin/aero2-sweep" slurm "$src/tests/sweep/small.yaml" "$@" >"$work/refused.log" 2>&1 ||
    rc=$?
  [ "$rc" -eq 2 ] || fail "$what: exit $rc, expected 2: $(cat "$work/refused.log")"
  grep -q "line break" "$work/refused.log" || fail "$what: no reason given: $(cat "$work/refused.log")"
}
refused "--out" --out "$work/new${nl}touch $work/pwned5${nl}"
[ -e "$work/new" ] && fail "--out with a newline: something was written"
refused "--time" --out "$work/t" --time "01:00:00${nl}touch $work/pwned6"
refused "--sbatch" --out "$work/s" --sbatch "--mem=1G${nl}touch $work/pwned7"
[ -e "$work/t" ] || [ -e "$work/s" ] && fail "a refused option left a folder behind"
ls "$work"/pwned* >/dev/null 2>&1 && fail "a refused option ran: $(ls "$work"/pwned*)"
echo "hostile_out_test: a line break in --out, --time and --sbatch refused (exit 2), nothing written"
