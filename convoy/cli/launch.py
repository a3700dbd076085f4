"""``convoy launch topology/X.toml``: start every process of a convoy on this machine.

One process per robot (``convoy agent``), plus the hub router for the hub shape, the world when
the topology has a ``[simulation]`` section and a shore dashboard when it says ``shore = true``.
Each child's output is prefixed with its name; Ctrl-C (or SIGTERM, or ``--duration``) stops them
all with SIGINT, then SIGTERM after a grace period and SIGKILL (``convoy.process``); any child that
dies on its own is reported with its exit code. The exit code is 0 if every child exited cleanly, else 1.
"""

from __future__ import annotations

import argparse
import sys
import threading
from dataclasses import dataclass, replace
from pathlib import Path

from convoy.config import load_topology, robot_overrides_for
from convoy.process import Supervisor
from convoy.settings import ConfigError
from convoy.transport import NetworkOptions, as_flags, robot_network, shore_network
from convoy.transport.history import DEFAULT_HISTORY_S
from convoy.transport.security import check_fleet_folder, fleet_of


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("topology", type=Path)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override topology or robot values")
    p.add_argument("--fleet", help="fleet name (default: the topology's)")
    p.add_argument(
        "--duration", type=float, default=0.0, help="stop everything after this many seconds (0: until Ctrl-C)"
    )
    p.add_argument("--perception", choices=("auto", "off"), default="auto", help="passed to every agent")
    p.add_argument("--no-world", action="store_true", help="do not start the simulated world")
    p.add_argument("--shore", action="store_true", help="also start a shore dashboard")
    p.add_argument("--grace", type=float, default=5.0, help="seconds between SIGINT and SIGTERM at shutdown")
    p.add_argument("--log-level", default="INFO", help="passed to every agent")
    p.add_argument(
        "--secure",
        type=Path,
        metavar="DIR",
        help="a fleet folder from `convoy fleet init` for this topology: every process with its own key",
    )


@dataclass
class Child:
    name: str
    argv: list[str]


def plan(args: argparse.Namespace) -> list[Child]:
    """The processes to start, in order (router, world, agents, shore)."""

    topo = load_topology(args.topology, args.set)
    fleet = args.fleet or topo.fleet
    net = topo.network
    secure = getattr(args, "secure", None)
    body = net.body_endpoint
    if secure is not None and body:
        raise ConfigError(
            f"{args.topology}: --secure does not cover body links yet (network.body_endpoint = {body!r} would be "
            "an unauthenticated camera and command link); launch a topology without body links"
        )
    if secure is not None:
        fleet = args.fleet or fleet_of(secure)
        check_fleet_folder(
            secure,
            fleet,
            [(r.id, r.rank) for r in topo.robots],
            net,
            world=topo.simulation is not None and not args.no_world,
        )
    common = dict(
        host=net.host,
        base_port=net.base_port,
        hub=net.hub_endpoint,
        lease_ms=net.lease_ms,
        debounce_ms=net.debounce_ms or None,
    )
    exe = [sys.executable, "-m", "convoy.cli.main"]
    sets = [a for s in args.set for a in ("--set", s)]
    children = []

    def flags(opts: NetworkOptions) -> list[str]:
        """A child's network flags: with --secure, its fleet folder (its config has the shape's endpoints)."""
        if secure is None:
            return as_flags(opts)
        return as_flags(replace(opts, connect=(), listen=(), mode=None)) + ["--secure", str(secure)]

    if net.shape == "hub":
        router = ["--secure", str(secure)] if secure is not None else ["--listen", net.hub_endpoint]
        children.append(Child("router", exe + ["router", *router]))
    if topo.simulation is not None and not args.no_world:
        world_flags = ["--fleet", fleet]
        if secure is not None:
            world_flags += ["--secure", str(secure)]
        elif net.shape == "mesh" and body:
            # Bodies on their own links: the world's fleet session only brings the truth to the shore.
            world_flags += ["--mode", "client", "--connect", f"tcp/{net.host}:{net.base_port}"]
        elif net.shape == "mesh":
            # The simulated ocean stands in for each robot's own hardware driver: it reaches every robot.
            world_flags += ["--mode", "peer"]
            for i in range(len(topo.robots)):
                world_flags += ["--connect", f"tcp/{net.host}:{net.base_port + i}"]
        elif net.shape == "hub":
            world_flags += ["--mode", "client", "--connect", net.hub_endpoint]
        if body:
            world_flags += ["--body", body]
        children.append(Child("world", exe + ["world", "--topology", str(args.topology)] + sets + world_flags))
    agent_flags = ["--body", body] if body else []
    if net.history_s != DEFAULT_HISTORY_S:
        agent_flags += ["--history-s", f"{net.history_s:g}"]
    if net.telemetry_hz:
        agent_flags += ["--telemetry-hz", f"{net.telemetry_hz:g}"]
    for i, (robot, path) in enumerate(zip(topo.robots, topo.robot_files)):
        opts = robot_network(net.shape, fleet, i, **common)
        robot_sets = [a for s in robot_overrides_for(robot.id, args.set) for a in ("--set", s)]
        argv = exe + [
            "agent",
            "--config",
            str(path),
            "--topology",
            str(args.topology),
            "--perception",
            args.perception,
            "--log-level",
            args.log_level,
        ]
        children.append(Child(robot.id, argv + robot_sets + flags(opts) + agent_flags))
    if args.shore or topo.shore:
        opts = shore_network(net.shape, fleet, **common)
        children.append(Child("shore", exe + ["shore"] + flags(opts)))
    return children


def _pump(name: str, stream, width: int) -> None:
    prefix = f"[{name:<{width}}] "
    for line in stream:
        sys.stdout.write(prefix + line.decode(errors="replace"))
        sys.stdout.flush()


def run(args: argparse.Namespace) -> int:
    children = plan(args)
    width = max(len(c.name) for c in children)
    sup = Supervisor(grace=args.grace)
    pumps = []
    for c in children:
        proc = sup.start(c.name, c.argv, env={"PYTHONUNBUFFERED": "1"}, pipe=True)
        t = threading.Thread(target=_pump, args=(c.name, proc.stdout, width), daemon=True)
        t.start()
        pumps.append(t)
        print(f"[launch] started {c.name} (pid {proc.pid})", flush=True)
    failed = False
    reported = set()
    for exited in sup.watch(args.duration):
        for name, rc in exited.items():
            reported.add(name)
            failed |= rc != 0
            print(f"[launch] {name} exited on its own with code {rc}", flush=True)
    codes = sup.stop_all()
    for c in children:
        if c.name in sup.forced:
            print(f"[launch] {c.name} did not stop within {args.grace} s; killed", flush=True)
        if c.name not in reported and codes[c.name] != 0:
            failed = True
            print(f"[launch] {c.name} exited with code {codes[c.name]}", flush=True)
    for t in pumps:
        t.join(timeout=1.0)
    print(f"[launch] all {len(children)} processes stopped" + (" (some failed)" if failed else ""), flush=True)
    return 1 if failed else 0
