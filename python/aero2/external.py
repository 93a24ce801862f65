"""Run a controller in this Python process for aero2d or aero2-eval (docs/external.md).

aero2 listens on a Unix socket (``controllers.external.socket``); this client connects, and once per period
is sent the measurement and the estimated state, and answers with the voltage::

    from aero2.external import serve

    def pd(state):                      # state.theta, state.omega, state.r [rad, rad/s], state.u_last [V]
        return -40.0 * (state.theta - state.r) - 8.0 * state.omega

    serve(pd)                           # socket path from AERO2_EXTERNAL_SOCKET or serve(pd, path=...)

The callable may also be an object with ``__call__(state)`` and an optional ``reset(state)``, called when
aero2 (re)starts the controller (``state.reset``). Standard library only.
"""
from __future__ import annotations

import json
import math
import os
import socket
import time
from dataclasses import dataclass
from typing import Callable, Optional

PROTOCOL = 1


@dataclass
class Hello:
    """What aero2 says on connect."""

    controller: str
    period_s: float
    base_period_s: float
    voltage_limit: float


@dataclass
class State:
    """One period's measurement and estimated state (SI units: rad, rad/s, s, V)."""

    seq: int
    tick: int
    t: float
    theta: float
    omega: float
    r: float
    u_last: float
    reset: bool


class ProtocolError(RuntimeError):
    pass


def _lines(sock: socket.socket):
    buf = b""
    while True:
        chunk = sock.recv(65536)
        if not chunk:
            return
        buf += chunk
        while b"\n" in buf:
            line, buf = buf.split(b"\n", 1)
            yield line


def connect(path: Optional[str] = None, timeout_s: float = 10.0) -> socket.socket:
    """Connects to aero2's socket, retrying until it listens (at most timeout_s)."""
    path = path or os.environ.get("AERO2_EXTERNAL_SOCKET")
    if not path:
        raise ProtocolError("no socket: pass path= or set AERO2_EXTERNAL_SOCKET")
    end = time.monotonic() + timeout_s
    while True:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            s.connect(path)
            return s
        except (FileNotFoundError, ConnectionRefusedError):
            s.close()
            if time.monotonic() > end:
                raise
            time.sleep(0.02)


def serve(controller: Callable[[State], float], path: Optional[str] = None, *, reconnect: bool = False,
          on_hello: Optional[Callable[[Hello], None]] = None) -> int:
    """Answers aero2's states with controller(state) until aero2 closes the connection.

    reconnect=True connects again after each close (aero2-eval starts one connection per run; aero2d accepts
    a new connection after a restart); it returns when the socket is gone. Returns the number of replies.
    """
    replies = 0
    while True:
        try:
            sock = connect(path, timeout_s=10.0 if replies == 0 or not reconnect else 2.0)
        except (FileNotFoundError, ConnectionRefusedError):
            return replies
        with sock:
            lines = _lines(sock)
            try:
                hello = json.loads(next(lines))
            except StopIteration:
                if not reconnect:
                    return replies
                continue
            if hello.get("aero2_external") != PROTOCOL:
                raise ProtocolError(f"unsupported protocol {hello!r}")
            if on_hello:
                on_hello(Hello(hello["controller"], hello["period_s"], hello["base_period_s"],
                               hello["voltage_limit"]))
            for line in lines:
                m = json.loads(line)
                state = State(m["seq"], m["tick"], m["t"], m["theta"], m["omega"], m["r"], m["u_last"],
                              m["reset"])
                if state.reset and hasattr(controller, "reset"):
                    controller.reset(state)
                u = float(controller(state))
                if not math.isfinite(u):
                    raise ProtocolError(f"controller returned {u!r} at seq {state.seq}")
                # repr() of a float round-trips exactly: aero2 reads the very double computed here.
                sock.sendall(('{"seq":%d,"u":%s}\n' % (state.seq, repr(u))).encode())
                replies += 1
        if not reconnect:
            return replies
