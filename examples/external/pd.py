#!/usr/bin/env python3
"""A PD controller for the Aero 2's pitch, run as an external controller (docs/external.md).

    controllers:
      external:
        socket: external.sock
        period_ms: 10
        command: [python3, ../examples/external/pd.py, --kp, "200", --kd, "60"]   # in this file's folder

u = u0 − kp·(θ − r) − kd·ω̂ with u0 = gravity/input_gain·sin(r) (the voltage that holds the beam at r on the
nominal model), clamped to the voltage limit aero2 announced. Optional fault injection for tests:
--sleep-every N --sleep-s S (sleep S seconds before every N-th reply), --exit-after N (exit after N replies).
"""
import argparse
import math
import os
import sys
import time

from _client import serve  # noqa: E402  (aero2.external, or its file in a bare source tree)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--socket", default=None, help="default: $AERO2_EXTERNAL_SOCKET")
    ap.add_argument("--kp", type=float, default=200.0, help="V/rad")
    ap.add_argument("--kd", type=float, default=60.0, help="V/(rad/s)")
    ap.add_argument("--gravity", type=float, default=0.8185, help="model: d_S·m·g/J_p [1/s²]")
    ap.add_argument("--input-gain", type=float, default=0.0682, help="model: 2·k_u [rad/(s²·V)]")
    ap.add_argument("--sleep-every", type=int, default=0)
    ap.add_argument("--sleep-s", type=float, default=0.0)
    ap.add_argument("--exit-after", type=int, default=0)
    ap.add_argument("--reconnect", action="store_true", help="serve one connection after another")
    a = ap.parse_args()
    limit = [24.0]
    count = [0]

    def on_hello(h):
        limit[0] = h.voltage_limit

    def pd(s):
        count[0] += 1
        if a.exit_after and count[0] > a.exit_after:
            os._exit(0)  # a controller process that dies mid-run
        if a.sleep_every and count[0] % a.sleep_every == 0:
            time.sleep(a.sleep_s)
        u0 = a.gravity / a.input_gain * math.sin(s.r)
        u = u0 - a.kp * (s.theta - s.r) - a.kd * s.omega
        return max(-limit[0], min(limit[0], u))

    serve(pd, a.socket, reconnect=a.reconnect, on_hello=on_hello)
    return 0


if __name__ == "__main__":
    sys.exit(main())
