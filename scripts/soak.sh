#!/usr/bin/env bash
# The soak (docs/reliability.md): aero2d on the simulated plant in real time for SECONDS under telemetry
# (every tick), binary recording, control-socket load (a status request every 50 ms, a reference change every
# 2 s) and CPU stress (stress-ng at nice 19, one worker per CPU), then the checks:
#   telemetry gaps 0 · recorded rows = executed ticks, 0 lost, no torn tail · exit code 0 ·
#   RSS growth after the first minute ≤ 1 MiB · open fds at the end = at the start · wake-up latency (reported).
#
#   scripts/soak.sh [SECONDS] [--no-stress]       default 3600; needs build/bin/aero2d (make build)
#
# Prints one line per check and a JSON summary (also written to $OUT/soak-summary.json); exit 1 if a check
# fails. The first minute is excluded from the RSS figure (allocator and page-cache warm-up); for runs of a
# minute or less the growth is taken after the first 10 %.
set -euo pipefail
cd "$(dirname "$0")/.."
DURATION=${1:-3600}
STRESS=1
[ "${2:-}" = "--no-stress" ] && STRESS=0
BIN=${BUILD_DIR:-build}/bin
OUT=${OUT:-$(mktemp -d /tmp/aero2-soak-XXXXXX)}
mkdir -p "$OUT"
SOCK="$OUT/ctl.sock"
REC="$OUT/soak.bin"
[ -x "$BIN/aero2d" ] || { echo "soak: $BIN/aero2d missing (make build)"; exit 2; }

PORT=$(python3 -c 'import socket; s=socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
cat >"$OUT/soak.yaml" <<YAML
controller: lqi
rt: {priority: 80, require: false}
telemetry: {enabled: true, host: 127.0.0.1, port: $PORT, decimation: 1}
control_socket: {path: $SOCK, max_clients: 16}
record: {directory: $OUT, path: $REC, format: binary}
daemon: {start_profile: paper_80s}
YAML

# Telemetry receiver: counts datagrams and gaps in aero2.seq (the sender's per-datagram sequence).
python3 - "$PORT" "$OUT/telemetry.json" <<'PY' &
import json, signal, socket, sys
port, out = int(sys.argv[1]), sys.argv[2]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
s.bind(("127.0.0.1", port))
s.settimeout(0.5)
open(out + ".ready", "w").close()  # the daemon starts only once the receiver listens
stats = {"received": 0, "gaps": 0, "missing": 0, "parse_errors": 0, "final": False}
last = None
running = True
def stop(*_):
    global running
    running = False
signal.signal(signal.SIGTERM, stop)
while running:
    try:
        data = s.recv(65536)
    except socket.timeout:
        continue
    try:
        a = json.loads(data)["aero2"]
    except Exception:
        stats["parse_errors"] += 1
        continue
    seq = a["seq"]
    if last is not None and seq != last + 1:
        stats["gaps"] += 1
        stats["missing"] += max(0, seq - last - 1)
    last = seq
    stats["received"] += 1
    stats["final"] = stats["final"] or a.get("final") == 1
json.dump(stats, open(out, "w"))
PY
RX=$!
for _ in $(seq 1 600); do [ -e "$OUT/telemetry.json.ready" ] && break; sleep 0.1; done

"$BIN/aero2d" --config "$OUT/soak.yaml" >"$OUT/stdout.json" 2>"$OUT/stderr.txt" &
PID=$!
for _ in $(seq 1 600); do
  kill -0 $PID 2>/dev/null || { echo "soak: aero2d exited at start:"; cat "$OUT/stderr.txt"; kill $RX; exit 1; }
  [ -S "$SOCK" ] && "$BIN/aero2ctl" --socket "$SOCK" status >/dev/null 2>&1 && break
  sleep 0.1
done
"$BIN/aero2ctl" --socket "$SOCK" status >/dev/null

fds() { ls "/proc/$PID/fd" | wc -l; }
rss_kib() { awk '/^VmRSS:/ {print $2}' "/proc/$PID/status"; }
FD_START=$(fds)
STRESS_PID=
if [ $STRESS -eq 1 ] && command -v stress-ng >/dev/null; then
  # At nice 19: the workers still take every idle cycle (the SCHED_FIFO loop preempts them either way, and
  # shares caches and memory bandwidth with them), but other work on the machine keeps its share of the CPU.
  nice -n 19 stress-ng --cpu "$(nproc)" --timeout "${DURATION}s" --quiet &
  STRESS_PID=$!
fi

# Control-socket load.
python3 - "$SOCK" "$DURATION" >"$OUT/control.json" <<'PY' &
import json, socket, sys, time
path, duration = sys.argv[1], float(sys.argv[2])
end = time.monotonic() + duration
n, errors, k = 0, 0, 0
while time.monotonic() < end:
    try:
        c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        c.settimeout(5)
        c.connect(path)
        f = c.makefile("rwb")
        while time.monotonic() < end:
            k += 1
            req = {"cmd": "status"} if k % 40 else {"cmd": "set_reference", "deg": (k // 40 % 5) * 5.0}
            f.write((json.dumps(req) + "\n").encode()); f.flush()
            if not json.loads(f.readline()).get("ok"):
                errors += 1
            n += 1
            time.sleep(0.05)
    except Exception:
        errors += 1
        time.sleep(0.5)
print(json.dumps({"requests": n, "errors": errors}))
PY
LOAD=$!

START=$(date +%s)
WARM=$(( DURATION > 60 ? 60 : DURATION / 10 ))
RSS_WARM=
RSS_MAX=0
: >"$OUT/rss.txt"
while [ $(( $(date +%s) - START )) -lt "$DURATION" ]; do
  sleep 1
  r=$(rss_kib)
  echo "$(( $(date +%s) - START )) $r $(fds)" >>"$OUT/rss.txt"
  if [ $(( $(date +%s) - START )) -ge "$WARM" ]; then
    [ -z "$RSS_WARM" ] && RSS_WARM=$r
    [ "$r" -gt "$RSS_MAX" ] && RSS_MAX=$r
  fi
done
wait $LOAD || true
FD_END=$(fds)
RSS_END=$(rss_kib)
kill -TERM $PID
set +e
wait $PID
CODE=$?
set -e
[ -n "$STRESS_PID" ] && { kill $STRESS_PID 2>/dev/null || true; wait $STRESS_PID 2>/dev/null || true; }
sleep 1
kill -TERM $RX; wait $RX || true

python3 - "$OUT" "$REC" "$CODE" "$FD_START" "$FD_END" "${RSS_WARM:-0}" "$RSS_MAX" "$RSS_END" "$DURATION" "$STRESS" <<'PY'
import json, struct, sys
out, rec, code, fd0, fd1, rss_warm, rss_max, rss_end, duration, stress = sys.argv[1:]
st = json.load(open(out + "/stdout.json"))
tel = json.load(open(out + "/telemetry.json"))
ctl = json.load(open(out + "/control.json"))
data = open(rec, "rb").read()
assert data[:8] == b"AERO2REC"
(hlen,) = struct.unpack("<I", data[12:16])
body = data[16 + hlen:]
rows, torn = len(body) // 96, len(body) % 96
breaks = sum(1 for i in range(1, rows) if struct.unpack_from("<Q", body, 96 * i)[0] != struct.unpack_from("<Q", body, 96 * (i - 1))[0] + 1)
ticks = st["loop"]["ticks"]
growth = (int(rss_max) - int(rss_warm)) / 1024.0
w = st["loop"]["wakeup_latency_us"]
checks = {
    "exit code 0": int(code) == 0,
    "telemetry gaps 0": tel["gaps"] == 0 and tel["parse_errors"] == 0,
    "telemetry received = sent": tel["received"] == st["telemetry"]["sent"],
    "recorded rows = executed ticks": rows == ticks and breaks == 0 and torn == 0,
    "record lost 0": st["record"]["lost"] == 0 and st["record"]["error"] == "",
    "RSS growth after warm-up <= 1 MiB": growth <= 1.0,
    "fd count back to start": int(fd1) == int(fd0),
    "control requests answered": ctl["errors"] == 0 and ctl["requests"] > 0,
}
summary = {
    "duration_s": float(duration), "cpu_stress": stress == "1", "ticks": ticks, "recorded_rows": rows,
    "sequence_breaks": breaks, "torn_bytes": torn, "record_lost": st["record"]["lost"],
    "telemetry": tel, "telemetry_sent": st["telemetry"]["sent"], "control": ctl,
    "overruns": st["loop"]["overruns"], "skipped_periods": st["loop"]["skipped_periods"],
    "wakeup_latency_us": {"p50": w["p50"], "p99": w["p99"], "max": w["max"]},
    "rss_kib": {"after_warmup": int(rss_warm), "max_after_warmup": int(rss_max), "end": int(rss_end)},
    "rss_growth_mib": round(growth, 3), "fds": {"start": int(fd0), "end": int(fd1)},
    "checks": checks,
}
json.dump(summary, open(out + "/soak-summary.json", "w"), indent=1)
for k, v in checks.items():
    print(("ok   " if v else "FAIL ") + k)
print(json.dumps(summary))
sys.exit(0 if all(checks.values()) else 1)
PY
