"""``convoy world --topology T``: the simulated ocean (bodies, currents, cameras) on the network."""

from __future__ import annotations

import argparse
from pathlib import Path

from convoy.cli.logs import setup_logging
from convoy.config import load_topology
from convoy.settings import ConfigError
from convoy.sim.node import WorldNode
from convoy.sim.world import RobotSpec
from convoy.transport import body_network, install_signal_handlers
from convoy.transport.session import add_network_arguments, add_secure_argument, options_from_args


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--topology", type=Path, required=True)
    p.add_argument("--rate", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--seed", type=int, default=None, help="override the topology's simulation seed")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--log-level", default="INFO")
    add_network_arguments(p)
    add_secure_argument(p)
    p.add_argument(
        "--body",
        default="",
        metavar="ENDPOINT",
        help="listen here for the robots' body links (camera out, commands in), apart from the fleet "
        "network; default: both on the fleet session",
    )


def run(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    if not args.rate > 0:
        raise ConfigError(f"--rate must be > 0, got {args.rate}")
    topology = load_topology(args.topology, args.set)
    if topology.simulation is None:
        raise ConfigError(f"{topology.source}: has no [simulation] section, so there is no world to run")
    opts = options_from_args(args, fleet=topology.fleet, node="world")
    if opts.identity is not None and args.body:
        raise ConfigError("--secure does not cover a --body link yet (it would take unauthenticated commands)")
    node = WorldNode(
        topology.simulation,
        [RobotSpec.of(r) for r in topology.robots],
        opts,
        rate=args.rate,
        seed=args.seed,
        body=body_network(opts.fleet, args.body, "world", lease_ms=opts.lease_ms) if args.body else None,
    )
    install_signal_handlers(node.stop)
    return node.run()
