"""``convoy record --fleet F --out FILE.mcap``: record every key of a fleet to an MCAP file.

One channel per key with the raw msgpack payloads (for ``convoy replay`` and ``convoy report``),
the liveliness tokens, and the viewable channels with Foxglove's schemas (open the file in
Foxglove). Stops after ``--duration`` or on Ctrl-C / SIGTERM and finishes the file; a recorder
killed outright leaves a file that ``replay`` and ``report`` recover up to its last whole chunk.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

from convoy.settings import ConfigError
from convoy.shore.recording import McapSink
from convoy.shore.station import ShoreStation
from convoy.transport import install_signal_handlers
from convoy.transport.session import add_network_arguments, add_secure_argument, options_from_args

POLL_S = 0.02


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_network_arguments(p)
    add_secure_argument(p)
    p.add_argument("--out", type=Path, required=True, metavar="FILE.mcap", help="the recording (overwritten)")
    p.add_argument("--duration", type=float, default=0.0, help="seconds to record (0: until Ctrl-C)")
    p.add_argument("--no-views", action="store_true", help="raw channels only (no Foxglove viewable channels)")
    p.add_argument("--format", choices=("table", "json"), default="table", help="what to print at the end")


def run(args: argparse.Namespace) -> int:
    if args.duration < 0:
        raise ConfigError(f"--duration must be ≥ 0, got {args.duration}")
    opts = options_from_args(args, node="shore")
    sink = McapSink(args.out, opts.fleet, views=not args.no_views)
    stop = threading.Event()
    install_signal_handlers(stop)
    t0 = time.monotonic()
    try:
        with ShoreStation(opts, sinks=[sink]) as station:
            print(f"convoy record: fleet {opts.fleet} → {args.out}", file=sys.stderr, flush=True)
            while not stop.is_set() and not (args.duration and time.monotonic() - t0 >= args.duration):
                station.poll()
                stop.wait(POLL_S)
            station.poll()
            dropped = station.dropped
    except OSError:
        if sink.failed is None:
            raise
        print(f"convoy record: {sink.failed}; the file keeps the chunks written before", file=sys.stderr)
        return 1
    counts = {k: c.as_dict() for k, c in sorted(sink.counts.items())}
    result = {
        "file": str(args.out),
        "fleet": opts.fleet,
        "seconds": round(time.monotonic() - t0, 1),
        "messages": sum(c["messages"] for c in counts.values()),
        "missing": sum(c["missing"] for c in counts.values()),
        "dropped": dropped,
        "channels": counts,
    }
    if args.format == "json":
        print(json.dumps(result))
    else:
        print(
            f"{args.out}: {result['seconds']:.0f} s, {result['messages']} messages, {result['missing']} missing "
            f"by seq, {dropped} dropped from the queue"
        )
        for key, c in counts.items():
            print(f"  {key:<48}{c['messages']:>8}  seq {c['first_seq']}..{c['last_seq']}  missing {c['missing']}")
    return 0
