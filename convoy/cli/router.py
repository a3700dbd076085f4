"""``convoy router --listen tcp/HOST:PORT``: a Zenoh router for the hub shape (no zenohd needed)."""

from __future__ import annotations

import argparse
import threading
from pathlib import Path

from convoy.transport import NetworkOptions, install_signal_handlers, open_session


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", required=True)
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="other routers to link with")
    p.add_argument("--zenoh-config", type=str, default=None, metavar="FILE")


def run(args: argparse.Namespace) -> int:

    opts = NetworkOptions(
        fleet="router",
        mode="router",
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        zenoh_config=Path(args.zenoh_config) if args.zenoh_config else None,
    )
    stop = threading.Event()
    install_signal_handlers(stop)
    with open_session(opts):
        stop.wait()
    return 0
