"""Transport: state hop latency between processes and shore loss for N robots at 10 Hz.

Starts ``--robots`` real ``convoy agent`` processes (perception off) in a fresh fleet on loopback,
and an observer session in this process that subscribes to every robot's state the way the shore
does. Each state carries its sender's wall-clock stamp; the observer stamps arrival in its Zenoh
callback (one host, one clock), so ``state_hop_*`` is the one-way latency from an agent process's
``put`` to another process's receipt, serialisation and validation included. ``shore_loss_ratio``
counts sequence gaps over the whole run. ``--secure`` runs the same with a throwaway secured fleet
(``convoy fleet init`` in a temporary folder): mutual TLS and access control on every link, the
observer holding the shore's key.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
import uuid
from datetime import UTC, datetime
from pathlib import Path

from convoy.bench.stats import percentile
from convoy.process import Supervisor
from convoy.transport import NetworkOptions, NetworkSettings, open_session
from convoy.transport.identity import load_identity
from convoy.transport.security import init_fleet
from convoy.wire import State, decode, keys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robots", type=int, default=20)
    p.add_argument("--seconds", type=float, default=10.0, help="measurement window after the fleet is up")
    p.add_argument("--fleet", default=None, help="fleet name (default: a fresh one), e.g. to record the bench")
    p.add_argument("--secure", action="store_true", help="mutual TLS and access control (a throwaway fleet's keys)")


def run(args: argparse.Namespace) -> dict:
    import zenoh

    fleet = args.fleet or f"bench{uuid.uuid4().hex[:8]}"
    lock = threading.Lock()
    hops: list[float] = []
    seqs: dict[str, list[int]] = {}
    measuring = threading.Event()

    def on_state(sample: zenoh.Sample) -> None:
        arrival = time.time()
        msg = decode(sample.payload.to_bytes(), expect=State)
        if measuring.is_set():
            with lock:
                hops.append((arrival - msg.t) * 1000.0)
                seqs.setdefault(msg.sender, []).append(msg.seq)

    with tempfile.TemporaryDirectory() as tmp:
        observer, secure = _network(args, fleet, Path(tmp))
        with open_session(observer) as session, Supervisor(grace=10.0) as sup:
            sub = session.declare_subscriber(keys.all_robots(fleet, "state"), on_state)
            try:
                for i in range(args.robots):
                    cfg = Path(tmp) / f"r{i}.toml"
                    cfg.write_text(f'id = "r{i}"\nrank = {i}\nrole = "{"leader" if i == 0 else "follower"}"\n')
                    agent = ["agent", "--config", str(cfg), "--fleet", fleet, "--perception", "off", *secure]
                    sup.start(f"r{i}", [sys.executable, "-m", "convoy.cli.main", *agent])
                # Wait until every robot is heard, then measure a clean window.
                deadline = time.monotonic() + 60
                measuring.set()
                while time.monotonic() < deadline:
                    with lock:
                        if len(seqs) == args.robots:
                            break
                    time.sleep(0.1)
                time.sleep(1.0)
                with lock:
                    hops.clear()
                    seqs.clear()
                time.sleep(args.seconds)
                measuring.clear()
            finally:
                sub.undeclare()
    received = sum(len(v) for v in seqs.values())
    expected = sum(max(v) - min(v) + 1 for v in seqs.values() if v)
    return {
        "robots": args.robots,
        "secure": bool(args.secure),
        "robots_heard": len(seqs),
        "seconds": args.seconds,
        "states_received": received,
        "state_rate_hz_per_robot": round(received / max(1, len(seqs)) / args.seconds, 2),
        "state_hop_p50_ms": round(percentile(hops, 50), 3),
        "state_hop_p99_ms": round(percentile(hops, 99), 3),
        "state_hop_max_ms": round(max(hops), 3) if hops else None,
        "shore_loss_ratio": round(1 - received / expected, 6) if expected else None,
        "cpu_count": os.cpu_count(),
    }


def _network(args: argparse.Namespace, fleet: str, tmp: Path) -> tuple[NetworkOptions, list[str]]:
    """The observer's options and the agents' extra flags: the default loopback fleet, or with
    ``--secure`` a throwaway secured one (its folder in ``tmp``; the observer holds the shore's key)."""
    if not args.secure:
        return NetworkOptions(fleet=fleet), []
    folder = tmp / "fleet"
    robots = [(f"r{i}", i) for i in range(args.robots)]
    init_fleet(folder, fleet, robots, NetworkSettings(), simulated=False, now=datetime.now(UTC))
    return NetworkOptions(fleet=fleet, identity=load_identity(folder, "shore")), ["--secure", str(folder)]
