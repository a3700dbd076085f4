"""``convoy router --listen tcp/HOST:PORT``: a Zenoh router for the hub shape (no zenohd needed).

``--secure DIR`` runs the fleet's hub router (node ``router`` of a hub-shaped fleet folder): it
listens where the fleet's config says, over mutual TLS, and enforces every robot's access rules.
"""

from __future__ import annotations

import argparse
import threading
from pathlib import Path

from convoy.settings import ConfigError
from convoy.transport import NetworkOptions, install_signal_handlers, open_session
from convoy.transport.identity import load_identity
from convoy.transport.session import DEFAULT_LEASE_MS, add_secure_argument


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="required without --secure")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="other routers to link with")
    p.add_argument("--zenoh-config", type=str, default=None, metavar="FILE")
    add_secure_argument(p)


def run(args: argparse.Namespace) -> int:
    identity = None
    if args.secure is not None:
        identity = load_identity(args.secure, "router")
        if args.zenoh_config:
            raise ConfigError(f"--zenoh-config: not with --secure (the router's config is {identity.config})")
        for e in [*args.listen, *args.connect]:
            if not e.startswith("tls/"):
                raise ConfigError(f"{e}: a secured fleet links only over TLS (tls/HOST:PORT)")
    elif not args.listen:
        raise ConfigError("--listen ENDPOINT is required (or --secure DIR: the fleet's hub router)")
    opts = NetworkOptions(
        fleet=identity.fleet if identity else "router",
        mode="router",
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        zenoh_config=Path(args.zenoh_config) if args.zenoh_config else None,
        lease_ms=identity.lease_ms if identity else DEFAULT_LEASE_MS,
        identity=identity,
    )
    stop = threading.Event()
    install_signal_handlers(stop)
    with open_session(opts):
        stop.wait()
    return 0
