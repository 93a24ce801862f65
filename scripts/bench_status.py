#!/usr/bin/env python3
"""What one `status` costs aero2d: an idle daemon on the simulated plant (LQI, no telemetry), one
connection, N requests one after the other; prints the median and p90 round trip and the reply size.

    scripts/bench_status.py BIN_DIR [N]            e.g. build/bin, build-sanitize/bin
    scripts/bench_status.py BIN_DIR --flooders K   K connections each send 200 status and read none: the
                                                   replies queued to them 0.1, 0.25 and 0.5 s later

The control socket serves one request per client per round, so this cost times the number of busy clients
is what a new client can wait; flooders stop costing anything once their buffers are full and the server
pauses them (docs/reliability.md "Sanitizers")."""
import fcntl
import os
import shutil
import socket
import statistics
import subprocess
import struct
import sys
import tempfile
import termios
import time


def flood(sock: str, k: int, reply_bytes: int) -> None:
    clients = []
    for _ in range(k):
        c = socket.socket(socket.AF_UNIX)
        c.connect(sock)
        c.setblocking(False)
        c.sendall(b'{"cmd":"status"}\n' * 200)  # 3.4 KB: fits the socket buffer
        clients.append(c)
    start = time.perf_counter()
    for at in (0.1, 0.25, 0.5):
        time.sleep(max(0.0, at - (time.perf_counter() - start)))
        queued = sum(struct.unpack("i", fcntl.ioctl(c, termios.FIONREAD, b"\0" * 4))[0] for c in clients)
        print(f"{k} flooders, {at} s: {queued} bytes queued to them (~{queued // reply_bytes} replies)")
    for c in clients:
        c.close()


def main() -> int:
    if len(sys.argv) not in (2, 3, 4) or (len(sys.argv) == 4 and sys.argv[2] != "--flooders"):
        print(__doc__, file=sys.stderr)
        return 2
    bin_dir = sys.argv[1]
    flooders = int(sys.argv[3]) if len(sys.argv) == 4 else 0
    n = int(sys.argv[2]) if len(sys.argv) == 3 else 1000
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
        if flooders > 0:
            flood(sock, flooders, len(reply))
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
