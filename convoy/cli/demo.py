"""``convoy demo``: the world, three robots and the live shore dashboard on this machine.

Runs the embedded default topology (``topology/demo.toml``: a leader and two followers in the
simulated ocean) as real processes — one world and one agent per robot, exactly what ``convoy
launch`` starts — in a fresh fleet, shows the shore dashboard until Ctrl-C or ``--duration``, stops
everything and prints a summary per follower: the share of time the robot ahead was in its
camera's view, the number and length of its tracks (the paper's: runs of true positives with at
most 3 s of interruption) and the mean distance it kept.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import uuid
from dataclasses import replace
from pathlib import Path

from convoy.cli.launch import plan
from convoy.cli.shore import add_foxglove_arguments, foxglove_sinks
from convoy.config import load_topology
from convoy.files import shipped
from convoy.process import Supervisor
from convoy.shore.recorder import ConvoyRecorder
from convoy.shore.recording import McapSink
from convoy.shore.report import DEFAULT_WARMUP_S
from convoy.shore.station import ShoreStation
from convoy.transport import shore_network
from convoy.transport.identity import load_identity
from convoy.transport.security import fleet_of

DEFAULT_TOPOLOGY = shipped("topology") / "demo.toml"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--topology", type=Path, default=DEFAULT_TOPOLOGY, help="default: the embedded demo topology")
    p.add_argument("--duration", type=float, default=0.0, help="seconds to run (0: until Ctrl-C)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--perception", choices=("auto", "off"), default="auto")
    p.add_argument("--format", choices=("table", "json"), default="table", help="summary format")
    p.add_argument("--no-dashboard", action="store_true", help="no live table (for scripts and CI)")
    p.add_argument(
        "--warmup", type=float, default=DEFAULT_WARMUP_S, help="seconds at the start left out of the summary"
    )
    p.add_argument("--record", type=Path, default=None, metavar="FILE.mcap", help="record the demo (see convoy record)")
    p.add_argument(
        "--secure",
        type=Path,
        metavar="DIR",
        help="a fleet folder made for the topology (convoy fleet init): run it with TLS and access control",
    )
    add_foxglove_arguments(p)


def run(args: argparse.Namespace) -> int:
    topo = load_topology(args.topology, args.set)
    # A fresh fleet per run; a secured fleet's name is its folder's (its rules hold that name).
    fleet = fleet_of(args.secure) if args.secure is not None else f"demo-{uuid.uuid4().hex[:8]}"
    launch_args = argparse.Namespace(
        topology=args.topology,
        set=args.set,
        fleet=fleet,
        perception=args.perception,
        no_world=False,
        shore=False,
        log_level="INFO",
        secure=args.secure,
    )
    children = plan(launch_args)
    logdir = Path(tempfile.mkdtemp(prefix="convoy-demo-"))
    net = topo.network
    opts = shore_network(
        net.shape,
        fleet,
        host=net.host,
        base_port=net.base_port,
        hub=net.hub_endpoint,
        lease_ms=net.lease_ms,
        debounce_ms=net.debounce_ms or None,
    )
    if args.secure is not None:
        identity = load_identity(args.secure, "shore")
        opts = replace(opts, connect=(), listen=(), mode=None, identity=identity)
    recorder = ConvoyRecorder([r.id for r in topo.robots])
    sinks = [McapSink(args.record, fleet)] if args.record is not None else []
    sinks += foxglove_sinks(args, fleet)
    sup = Supervisor(grace=8.0)
    died: dict[str, int] = {}
    t0 = time.monotonic()
    try:
        # A hub's router first: the shore, a client of it, waits for it to open its session.
        for c in children:
            if c.name == "router":
                sup.start(c.name, c.argv, log=logdir / f"{c.name}.log")
        with ShoreStation(opts, recorder, sinks) as station:
            # The shore listens before the fleet starts, so a recording holds every message from seq 1.
            for c in children:
                if c.name != "router":
                    sup.start(c.name, c.argv, log=logdir / f"{c.name}.log")
            live = None
            if not args.no_dashboard:
                from rich.console import Console, Group
                from rich.live import Live
                from rich.text import Text

                # With --format json the table goes to stderr, so stdout holds the summary alone.
                console = Console(stderr=True) if args.format == "json" else None
                live = Live(station.render(), refresh_per_second=4, console=console)
                live.start()
            try:
                for exited in sup.watch(args.duration):
                    station.poll()
                    died.update(exited)
                    if live is not None:
                        footer = Text(
                            f"demo fleet {fleet} · {time.monotonic() - t0:5.0f} s · logs in {logdir} · Ctrl-C to stop"
                            + (f" · exited: {died}" if died else "")
                        )
                        live.update(Group(station.render(), footer))
            finally:
                if live is not None:
                    live.stop()
                station.poll()
                # The fleet stops while the shore still listens: a recording ends with each publisher's last message.
                for name, rc in sup.stop_all().items():
                    if rc != 0 and name not in died:
                        died[name] = rc
                station.poll()
    finally:
        for name, rc in sup.stop_all().items():
            if rc != 0 and name not in died:
                died[name] = rc
    recorder.trim(args.warmup)
    summary = {
        "fleet": fleet,
        "seconds": round(time.monotonic() - t0, 1),
        "followers": recorder.summary(),
        "exited": died,
        "logs": str(logdir),
    }
    if args.record is not None:
        summary["record"] = str(args.record)
    bad = {k: v for k, v in died.items() if v not in (0, -2)}
    if args.format == "json":
        print(json.dumps(summary))
    else:
        print(f"\nconvoy demo: {summary['seconds']:.0f} s, fleet {fleet} (logs: {logdir})")
        print(
            f"{'follower':<10}{'in view':>9}{'tracks':>8}{'mean track s':>14}{'longest s':>11}{'mean distance m':>17}"
        )
        for f in summary["followers"]:
            dist = "-" if f["mean_distance_m"] is None else f"{f['mean_distance_m']:.2f}"
            print(
                f"{f['id']:<10}{f['in_view'] * 100:>8.1f}%{f['tracks']:>8}{f['mean_track_s']:>14.1f}"
                f"{f['longest_track_s']:>11.1f}{dist:>17}"
            )
        if bad:
            print(f"processes that failed: {bad} (see {logdir})", file=sys.stderr)
    return 1 if bad else 0
