"""``convoy fleet init --topology T --out DIR``: a fleet's identities and who may do what.

Writes a new folder (never over an existing one): the fleet's certificate authority (``ca.crt``,
and ``ca.key``, which belongs on no robot), and for each node (every robot, ``shore``, ``world``
when the topology simulates, ``router`` in the hub shape) ``<name>.key`` (0600), ``<name>.crt`` and
``<name>.json5``, its Zenoh config with mutual TLS and access control, plus ``fleet.json``. Then
``--secure DIR`` on ``agent``, ``shore``, ``world``, ``router``, ``record``, ``launch`` and ``demo``.
"""

from __future__ import annotations

import argparse
import json
from datetime import UTC, datetime
from pathlib import Path

from convoy.config import load_topology
from convoy.transport.security import DEFAULT_DAYS, init_fleet


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    init = sub.add_parser("init", help="make a fleet folder: CA, a key and certificate per node, Zenoh configs")
    init.add_argument("--topology", type=Path, required=True, help="the convoy: its robots, ranks and network shape")
    init.add_argument("--out", type=Path, required=True, metavar="DIR", help="the new fleet folder (must not exist)")
    init.add_argument("--fleet", help="fleet name (default: the topology's)")
    init.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a topology value (network.…)"
    )
    init.add_argument("--days", type=int, default=DEFAULT_DAYS, help="how long the nodes' certificates are valid")
    init.add_argument("--format", choices=("table", "json"), default="table")


def run(args: argparse.Namespace) -> int:
    topo = load_topology(args.topology, args.set)
    fleet = args.fleet or topo.fleet
    members = init_fleet(
        args.out,
        fleet,
        [(r.id, r.rank) for r in topo.robots],
        topo.network,
        simulated=topo.simulation is not None,
        now=datetime.now(UTC),
        days=args.days,
        topology=str(args.topology),
    )
    if args.format == "json":
        print(json.dumps({"fleet": fleet, "out": str(args.out), "nodes": [m.name for m in members]}))
    else:
        print(f"fleet {fleet} ({topo.network.shape}) in {args.out}: " + ", ".join(m.name for m in members))
        print(f"keep {args.out / 'ca.key'} off the robots; each node needs ca.crt, fleet.json and its own three files")
    return 0
