"""``convoy faultproxy --listen HOST:PORT --target HOST:PORT``: a link with faults on demand.

Put it in front of a Zenoh endpoint (a robot connects to ``--listen`` instead of the router at
``--target``) and set faults at start (``--delay-ms``, ``--rate-kbit``, ``--drop-per-s``) or at run
time through its control port: ``convoy faultproxy --tell HOST:PORT cut`` (also ``cut hard``,
``restore``, ``delay S``, ``rate BPS``, ``drop PER_S``, ``stats``), which prints the proxy's JSON
reply. See :mod:`convoy.transport.faults`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading

from convoy.settings import UsageError
from convoy.transport import install_signal_handlers
from convoy.transport.faults import FaultProxy, parse_hostport, tell


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", metavar="HOST:PORT", help="where to accept connections (the endpoint to connect to)")
    p.add_argument("--target", metavar="HOST:PORT", help="the endpoint behind the proxy")
    p.add_argument("--control", metavar="HOST:PORT", help="serve the control protocol here (port 0: any free one)")
    p.add_argument("--delay-ms", type=float, default=0.0, help="hold every chunk this long, each way")
    p.add_argument("--rate-kbit", type=float, default=0.0, help="throttle each direction to this many kbit/s (0: none)")
    p.add_argument("--drop-per-s", type=float, default=0.0, help="close each connection at random at this rate")
    p.add_argument(
        "--tell", metavar="HOST:PORT", help="send COMMAND to a running proxy's control port and print its reply"
    )
    p.add_argument(
        "command", nargs="*", help="with --tell: cut [hard] | restore | delay S | rate BPS | drop PER_S | stats"
    )


def _hostport(text: str | None, flag: str) -> tuple[str, int]:
    if not text:
        raise UsageError(f"{flag} is required")
    try:
        return parse_hostport(text, flag)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    if args.tell:
        if not args.command:
            raise UsageError("--tell needs a command: cut [hard], restore, delay S, rate BPS, drop PER_S or stats")
        try:
            reply = tell(_hostport(args.tell, "--tell"), " ".join(args.command))
        except OSError as exc:
            raise UsageError(f"--tell {args.tell}: cannot reach a fault proxy there ({exc})") from None
        print(json.dumps(reply))
        return 0 if reply.get("ok") else 2
    if args.command:
        raise UsageError(f"unexpected arguments {' '.join(args.command)!r} (commands go with --tell HOST:PORT)")
    listen, target = _hostport(args.listen, "--listen"), _hostport(args.target, "--target")
    control = _hostport(args.control, "--control") if args.control else None
    for flag, value in (
        ("--delay-ms", args.delay_ms),
        ("--rate-kbit", args.rate_kbit),
        ("--drop-per-s", args.drop_per_s),
    ):
        if not (math.isfinite(value) and value >= 0):
            raise UsageError(f"{flag} must be a finite number ≥ 0, got {value:g}")
    proxy = FaultProxy(
        target,
        listen,
        delay_s=args.delay_ms / 1000.0,
        rate_bps=args.rate_kbit * 1000.0,
        drop_per_s=args.drop_per_s,
        control=control,
    )
    try:
        proxy.start()
    except OSError as exc:
        raise UsageError(f"cannot listen on {args.listen} or {args.control}: {exc.strerror or exc}") from None
    stop = threading.Event()
    install_signal_handlers(stop)
    where = f"fault proxy {proxy.endpoint} -> tcp/{target[0]}:{target[1]}"
    if control is not None:
        where += f", control {control[0]}:{proxy.control_port}"
    print(where, file=sys.stderr, flush=True)
    try:
        stop.wait()
    finally:
        proxy.close()
    return 0
