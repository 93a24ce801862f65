#!/usr/bin/env python3
"""A hostile external controller (docs/safety.md): drives the beam towards its stops on purpose.

    controllers:
      external:
        socket: external.sock
        period_ms: 2
        command: [python3, ../examples/external/hostile.py, --mode, bang]   # in this file's folder

Modes: `plus` / `minus` (constant ±limit), `bang` (full voltage towards the nearer stop), `reverse` (full
voltage towards one edge, reversed only --margin-deg before --edge-deg), `random` (uniform in ±limit every
update, --seed). Whatever it asks, the loop's safety filter keeps the beam in its envelope.
"""
import argparse
import math
import random
import sys

from _client import serve  # noqa: E402  (aero2.external, or its file in a bare source tree)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--socket", default=None, help="default: $AERO2_EXTERNAL_SOCKET")
    ap.add_argument("--mode", choices=["plus", "minus", "bang", "reverse", "random"], default="bang")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--edge-deg", type=float, default=58.0)
    ap.add_argument("--margin-deg", type=float, default=3.0)
    a = ap.parse_args()
    limit = [24.0]
    rng = random.Random(a.seed)
    direction = [1.0]
    turn = math.radians(a.edge_deg - a.margin_deg)

    def on_hello(h):
        limit[0] = h.voltage_limit

    def hostile(s):
        if a.mode == "plus":
            return limit[0]
        if a.mode == "minus":
            return -limit[0]
        if a.mode == "bang":
            return limit[0] if s.theta >= 0.0 else -limit[0]
        if a.mode == "reverse":
            if s.theta > turn:
                direction[0] = -1.0
            elif s.theta < -turn:
                direction[0] = 1.0
            return direction[0] * limit[0]
        return rng.uniform(-limit[0], limit[0])

    serve(hostile, a.socket, on_hello=on_hello)
    return 0


if __name__ == "__main__":
    sys.exit(main())
