"""``convoy shore``: watch a fleet from shore (live table, or one JSON snapshot for scripts)."""

from __future__ import annotations

import argparse
import json
import sys
import time

from convoy.settings import UsageError
from convoy.shore.live import DEFAULT_PORT, HOST, FoxgloveSink
from convoy.shore.station import ShoreStation
from convoy.transport.session import add_network_arguments, add_secure_argument, options_from_args


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_network_arguments(p)
    add_secure_argument(p)
    p.add_argument("--once", action="store_true", help="print one snapshot and exit")
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.add_argument("--wait", type=float, default=1.5, help="with --once: seconds to listen before the snapshot")
    p.add_argument(
        "--expect",
        type=int,
        default=0,
        metavar="N",
        help="with --once: return as soon as N robots form one chain (or --timeout passes, exit 1)",
    )
    p.add_argument("--timeout", type=float, default=10.0, help="with --expect: give up after this many seconds")
    p.add_argument("--refresh", type=float, default=0.25, help="dashboard refresh period, seconds")
    add_foxglove_arguments(p)


def add_foxglove_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--foxglove", action="store_true", help="serve the fleet live over Foxglove's WebSocket protocol on 127.0.0.1"
    )
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help="with --foxglove: the port (0: any free one)")


def foxglove_sinks(args: argparse.Namespace, fleet: str) -> list:
    """The live-view sink the flags ask for (none without --foxglove); says where it listens on stderr."""
    if not args.foxglove:
        return []
    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port must be in 0..65535, got {args.port}")
    sink = FoxgloveSink(fleet, args.port)
    print(f"Foxglove live view: ws://{HOST}:{sink.port}", file=sys.stderr, flush=True)
    return [sink]


def _table(snapshot: dict) -> str:
    lines = [f"fleet {snapshot['fleet']}   chain: {' <- '.join(snapshot['chain']) or '(none)'}"]
    lines.append(f"{'robot':<12}{'rank':>5}  {'predecessor':<12}{'mode':<11}{'age_s':>7}{'rate':>7}{'invalid':>8}")
    for r in snapshot["robots"]:
        age = "-" if r["age_s"] is None else f"{r['age_s']:.2f}"
        lines.append(
            f"{r['id']:<12}{r['rank']:>5}  {r['predecessor'] or '-':<12}{r['mode'] or '-':<11}{age:>7}"
            f"{r['rate_hz']:>7.1f}{r['invalid'] + r['invalid_rx']:>8}"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    opts = options_from_args(args, node="shore")
    with ShoreStation(opts, sinks=foxglove_sinks(args, opts.fleet)) as station:
        if args.once:
            t0 = time.monotonic()
            ok = True
            while True:
                station.poll()
                elapsed = time.monotonic() - t0
                snap = station.monitor.snapshot(time.monotonic())
                if args.expect:
                    if len(snap["chain"]) >= args.expect and elapsed >= 0.2:
                        break
                    if elapsed >= args.timeout:
                        ok = False
                        break
                elif elapsed >= args.wait:
                    break
                time.sleep(0.01)
            snap["elapsed_s"] = round(time.monotonic() - t0, 3)
            print(json.dumps(snap) if args.format == "json" else _table(snap))
            return 0 if ok else 1
        return station.dashboard(args.refresh, args.format)
