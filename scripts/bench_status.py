#!/usr/bin/env python3
"""What one `status` costs aero2d: an idle daemon on the simulated plant (LQI, no telemetry), one
connection, N requests one after the other; prints the median and p90 round trip and the reply size.

    scripts/bench_status.py BIN_DIR [N]      e.g. build/bin, build-sanitize/bin (ASan: see docs/reliability.md)

The control socket serves one request per client per round, so this cost times the number of busy clients
is what a new client can wait (docs/reliability.md "Sanitizers")."""
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time


def main() -> int:
    if len(sys.argv) not in (2, 3):
        print(__doc__, file=sys.stderr)
        return 2
    bin_dir, n = sys.argv[1], int(sys.argv[2]) if len(sys.argv) == 3 else 1000
    work = tempfile.mkdtemp(prefix="aero2-bench-status-")
    sock = os.path.join(work, "ctl.sock")
    config = os.path.join(work, "aero2d.yaml")
    with open(config, "w") as f:
        f.write("controller: lqi\n"
                "rt: {priority: 80, require: false}\n"
                "telemetry: {enabled: false}\n"
                f"control_socket: {{path: {sock}, idle_timeout_s: 600, first_request_timeout_s: 600}}\n"
                f"record: {{directory: {work}}}\n")
    with open(os.path.join(work, "stderr.txt"), "w") as err:
        daemon = subprocess.Popen([os.path.join(bin_dir, "aero2d"), "--config", config],
                                  stdout=subprocess.DEVNULL, stderr=err)
    try:
        for _ in range(600):
            if os.path.exists(sock) or daemon.poll() is not None:
                break
            time.sleep(0.05)
        if not os.path.exists(sock):
            print(f"bench_status: aero2d did not start (see {work}/stderr.txt)", file=sys.stderr)
            return 1
        conn = socket.socket(socket.AF_UNIX)
        conn.connect(sock)
        stream = conn.makefile("rwb")

        def request(line: bytes) -> bytes:
            stream.write(line + b"\n")
            stream.flush()
            return stream.readline()

        reply = b""
        for _ in range(20):  # warm-up
            request(b'{"cmd":"status"}')
        times_us = []
        for _ in range(n):
            start = time.perf_counter()
            reply = request(b'{"cmd":"status"}')
            times_us.append((time.perf_counter() - start) * 1e6)
        if b'"ok":true' not in reply.replace(b" ", b""):
            print(f"bench_status: status failed: {reply[:200]!r}", file=sys.stderr)
            return 1
        times_us.sort()
        print(f"{bin_dir}: status round trip over {n}: median {statistics.median(times_us):.0f} us, "
              f"p90 {times_us[int(0.9 * n)]:.0f} us; reply {len(reply)} bytes")
        request(b'{"cmd":"stop"}')
        daemon.wait(timeout=30)
        return 0
    finally:
        if daemon.poll() is None:
            daemon.kill()
            daemon.wait()
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
