"""``convoy world --topology T``: the simulated ocean (bodies, currents, cameras) on the network."""

from __future__ import annotations

import argparse
from pathlib import Path

from convoy.transport.session import add_network_arguments

HELP = "simulate every robot of a topology: camera frames out, commands in, ground truth on sim/truth"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--topology", type=Path, required=True)
    p.add_argument("--rate", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--seed", type=int, default=None, help="override the topology's simulation seed")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--log-level", default="INFO")
    add_network_arguments(p)


def run(args: argparse.Namespace) -> int:
    from convoy.agent.node import install_signal_handlers
    from convoy.cli.logs import setup_logging
    from convoy.config import load_topology
    from convoy.sim.node import WorldNode
    from convoy.transport.session import options_from_args

    setup_logging(args.log_level)
    topology = load_topology(args.topology, args.set)
    node = WorldNode(topology, options_from_args(args, fleet=topology.fleet), rate=args.rate, seed=args.seed)
    install_signal_handlers(node.stop)
    return node.run()
