"""``convoy replay FILE [--fleet F] [--rate R] [--loop]``: put a recording back onto Zenoh.

The recorded messages go out in log-time order at the recorded pace (``--rate 2``: twice as fast),
on their keys (``--fleet``: under another fleet name), with the liveliness tokens declared and
undeclared when they were, so ``convoy shore``, a second recorder or any subscriber sees the run
again. A file cut short (a recorder killed) is replayed as far as it reached the disk, and said so.
"""

from __future__ import annotations

import argparse
import json
import threading

from convoy.cli.report import read
from convoy.settings import ConfigError
from convoy.shore.replay import replay
from convoy.shore.report import fleet_of
from convoy.transport import install_signal_handlers
from convoy.transport.session import add_network_arguments, options_from_args


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("--rate", type=float, default=1.0, help="replay speed (1: as recorded)")
    p.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    add_network_arguments(p)


def run(args: argparse.Namespace) -> int:
    if not args.rate > 0:
        raise ConfigError(f"--rate must be > 0, got {args.rate}")
    rec = read(args.file)
    recorded = fleet_of(rec)
    opts = options_from_args(args, fleet=recorded)
    stop = threading.Event()
    install_signal_handlers(stop)
    result = replay(
        rec,
        opts,
        rename_to=args.fleet if args.fleet and args.fleet != recorded else None,
        rate=args.rate,
        loop=args.loop,
        stop=stop,
    )
    print(
        json.dumps(
            {
                "file": args.file,
                "fleet": opts.fleet,
                "recovered_s": round(rec.seconds, 3),
                "complete": rec.complete,
                "messages": result.messages,
                "tokens": result.tokens,
                "loops": result.loops,
                "seconds": result.seconds,
            }
        ),
        flush=True,
    )
    return 0
