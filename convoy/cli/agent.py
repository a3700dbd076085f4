"""``convoy agent --config robots/aqua-N.toml``: run one robot's agent (the same on every robot)."""

from __future__ import annotations

import argparse
from pathlib import Path

from convoy.agent.build import core_builder
from convoy.agent.camera import LocalCamera, parse_source
from convoy.agent.node import AgentNode
from convoy.cli.logs import setup_logging
from convoy.config import load_robot, load_topology
from convoy.settings import ConfigError
from convoy.transport import body_network, install_signal_handlers
from convoy.transport.history import DEFAULT_HISTORY_S
from convoy.transport.session import add_network_arguments, add_secure_argument, options_from_args


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, required=True, help="the robot's TOML (robots/aqua-N.toml)")
    p.add_argument("--topology", type=Path, help="the convoy's topology: fleet name and, for the leader, its mission")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a config value")
    p.add_argument(
        "--perception",
        choices=("auto", "off"),
        default="auto",
        help="off: membership and state only, every command zero (no model is loaded)",
    )
    p.add_argument(
        "--camera",
        default="zenoh",
        metavar="SOURCE",
        help="zenoh (frames on robot/<id>/camera, default), video:PATH or device:N (OpenCV)",
    )
    p.add_argument("--log-level", default="WARNING")
    add_network_arguments(p)
    add_secure_argument(p)
    add_body_arguments(p)


def add_body_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("body link and history")
    g.add_argument(
        "--body",
        default="",
        metavar="ENDPOINT",
        help="connect the body link (camera in, command out) here, apart from the fleet link (the "
        "simulated world's body endpoint); default: both on the fleet session",
    )
    g.add_argument(
        "--history-s",
        type=float,
        default=DEFAULT_HISTORY_S,
        metavar="S",
        help=f"seconds of state and telemetry cached for a shore to recover after an outage (default {DEFAULT_HISTORY_S:g})",
    )
    g.add_argument(
        "--telemetry-hz",
        type=float,
        default=0.0,
        metavar="HZ",
        help="publish telemetry at most this often (a slow link, e.g. an acoustic modem); 0: every frame",
    )


def run(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    if not 0 < args.history_s <= 3600:
        raise ConfigError(f"--history-s must be in (0, 3600], got {args.history_s:g}")
    if not 0 <= args.telemetry_hz <= 1000:
        raise ConfigError(f"--telemetry-hz must be in [0, 1000], got {args.telemetry_hz:g}")
    robot = load_robot(args.config, args.set)
    topology = load_topology(args.topology) if args.topology else None
    opts = options_from_args(args, fleet=topology.fleet if topology else None, node=robot.id)
    if opts.identity is not None:
        opts.identity.check_robot(robot.id, robot.rank, str(args.config))
        if args.body:
            raise ConfigError("--secure does not cover a --body link yet (it would take unauthenticated commands)")
    factory = None
    if args.perception == "auto":
        factory = core_builder(robot, args.config.parent, topology.simulation if topology else None)
    kind, arg = parse_source(args.camera)
    camera = LocalCamera(kind, arg) if kind != "zenoh" else None
    body = body_network(opts.fleet, args.body, "robot", lease_ms=opts.lease_ms) if args.body else None
    node = AgentNode(
        robot, opts, factory, camera=camera, body=body, history_s=args.history_s, telemetry_hz=args.telemetry_hz
    )
    install_signal_handlers(node.stop, node.wake)
    try:
        return node.run()
    finally:
        if camera is not None:
            camera.close()
