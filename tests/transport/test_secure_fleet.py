"""A secured fleet on loopback (issue 15): real agent processes with ``--secure``, in the local and hub shapes.

Each attack runs twice with the same body: on a secured fleet, where it must fail, and on the same
fleet without security, where it is marked ``xfail(strict=True)``: the attack of issue 15 works
there (a stranger's ``alive/0/evil`` becomes aqua-1's predecessor), so the test is seen to fail
without security, and the suite fails if it ever stops failing.
"""

from __future__ import annotations

import random
import threading
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import pytest

from convoy.shore.station import ShoreStation
from convoy.transport import NetworkOptions, NetworkSettings, open_session
from convoy.transport.identity import load_identity
from convoy.transport.security import init_fleet
from convoy.types import Command
from convoy.wire import CommandMsg, State, Telemetry, encode, keys
from tests.conftest import ROOT, Processes, free_port, free_port_block, shore_once, wait_until
from tests.transport.test_chain import freeze_aqua_2_and_thaw, pred_of, wait_for

pytestmark = pytest.mark.zenoh

FORGED = 10**6  # sequence numbers of forged messages start here, so an observer can tell them apart
SECURED = pytest.param(True, id="secured")


class Breach(AssertionError):
    """Something of the attack got through: the one failure the unsecured variant is expected to show
    (anything else, a chain that never formed say, fails that variant as it would any test)."""


def no_breach(ok: bool, what: str) -> None:
    if not ok:
        raise Breach(what)


OPEN = pytest.param(
    False,
    id="unsecured",
    marks=pytest.mark.xfail(strict=True, raises=Breach, reason="issue 15: on an unsecured fleet the attack works"),
)


@dataclass
class Fleet:
    """Agents of the shipped robots on loopback in a shape, with ``--secure`` or, for comparison, without."""

    procs: Processes
    fleet: str
    shape: str
    secure: bool
    robots: tuple[str, ...]
    tmp: Path
    port: int = field(default_factory=free_port)

    def __post_init__(self) -> None:
        self.net = NetworkSettings(shape=self.shape, hub_endpoint=f"tcp/127.0.0.1:{self.port}")
        self.dir = self.tmp / "fleet"
        if self.secure:
            ranks = [(r, int(r.rsplit("-", 1)[1])) for r in self.robots]
            init_fleet(self.dir, self.fleet, ranks, self.net, simulated=False, now=datetime.now(UTC))
        if self.shape == "hub":
            args = ["--secure", str(self.dir)] if self.secure else ["--listen", self.net.hub_endpoint]
            self.procs.start("router", "router", *args)

    @property
    def flags(self) -> list[str]:
        if self.secure:
            return ["--fleet", self.fleet, "--secure", str(self.dir)]
        if self.shape == "hub":
            return ["--fleet", self.fleet, "--mode", "client", "--connect", self.net.hub_endpoint]
        return ["--fleet", self.fleet]

    def start(self, robot: str) -> None:
        config = str(ROOT / "robots" / f"{robot}.toml")
        self.procs.start(robot, "agent", "--config", config, "--perception", "off", *self.flags)

    def options(self, node: str) -> NetworkOptions:
        """The options of an in-process session holding ``node``'s key (or none, unsecured)."""
        if self.secure:
            return NetworkOptions(fleet=self.fleet, identity=load_identity(self.dir, node))
        if self.shape == "hub":
            return NetworkOptions(fleet=self.fleet, mode="client", connect=(self.net.hub_endpoint,))
        return NetworkOptions(fleet=self.fleet)

    def strangers(self) -> dict[str, NetworkOptions]:
        """Sessions that hold no key of this fleet: what an attacker on the network can open."""
        # A stranger's open must not wait for ever on a handshake the fleet never completes.
        wait = ("connect/timeout_ms:1000", "connect/exit_on_failure:false")
        tcp = f"tcp/127.0.0.1:{self.port}"
        if self.shape == "local":
            plain = NetworkOptions(fleet=self.fleet)
        else:
            plain = NetworkOptions(fleet=self.fleet, connect=(tcp,), cfg=wait)
        if not self.secure:
            return {"plain session": plain}
        ca = str(self.dir / "ca.crt")
        tls = (
            *wait,
            "listen/endpoints:[]",
            f'transport/link/tls/root_ca_certificate:"{ca}"',
            "transport/link/tls/verify_name_on_connect:false",
        )
        if self.shape == "local":
            no_key = NetworkOptions(fleet=self.fleet, cfg=tls)
        else:
            no_key = NetworkOptions(fleet=self.fleet, connect=(f"tls/127.0.0.1:{self.port}",), cfg=tls)
        # A key and certificate named aqua-0 from another CA (a fleet folder made elsewhere, same names),
        # with its own access control off so that everything it tries leaves it.
        other = self.tmp / "impostor"
        ranks = [(r, int(r.rsplit("-", 1)[1])) for r in self.robots]
        init_fleet(other, self.fleet, ranks, self.net, simulated=False, now=datetime.now(UTC))
        impostor = NetworkOptions(
            fleet=self.fleet,
            mode="peer",  # a peer keeps trying in the background (a client's open would just fail)
            identity=load_identity(other, "aqua-0"),
            cfg=(*wait, "access_control/enabled:false"),
        )
        return {"plain session": plain, "TLS with the fleet's CA, no key": no_key, "aqua-0 of another CA": impostor}


class Tap:
    """A session's view: every sample and token of the fleet it receives (a Zenoh callback)."""

    def __init__(self) -> None:
        self.samples: list[tuple[str, bytes]] = []
        self.tokens: list[str] = []
        self.lock = threading.Lock()

    def on_sample(self, sample) -> None:
        with self.lock:
            self.samples.append((str(sample.key_expr), sample.payload.to_bytes()))

    def on_token(self, sample) -> None:
        with self.lock:
            self.tokens.append(str(sample.key_expr))

    def listen(self, session, fleet: str, key: str = "**") -> list:
        return [
            session.declare_subscriber(f"{keys.fleet_prefix(fleet)}/{key}", self.on_sample),
            session.liveliness().declare_subscriber(keys.alive_all(fleet), self.on_token, history=True),
        ]

    def keys_of(self, prefix: str, forged: bool) -> list[str]:
        """Keys under ``prefix`` of the samples carrying a forged sequence number (or the others)."""
        import msgpack

        with self.lock:
            items = list(self.samples)
        out = []
        for key, payload in items:
            try:
                seq = msgpack.unpackb(payload, raw=False).get("seq", 0)
            except Exception:
                seq = 0
            if key.startswith(prefix) and (isinstance(seq, int) and seq >= FORGED) == forged:
                out.append(key)
        return out


def forged_state(robot: str, k: int, rank: int = 0) -> bytes:
    return encode(State(sender=robot, seq=FORGED + k, t=time.time(), rank=rank, role="leader", mode="leading"))


def forged_cmd(robot: str, k: int) -> bytes:
    return encode(CommandMsg(sender=robot, seq=FORGED + k, t=time.time(), command=Command(forward=1.0)))


def hold_chain(station: ShoreStation, seconds: float, expected: dict[str, str | None]) -> None:
    """For ``seconds``, every snapshot of the shore shows each robot following the one it should."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        station.poll()
        snap = station.monitor.snapshot(time.monotonic())
        got = {robot: pred_of(snap, robot) for robot in expected}
        no_breach(got == expected, f"the chain changed: {got}, expected {expected}")
        time.sleep(0.02)


@pytest.mark.parametrize("shape", ["local", "hub"])
@pytest.mark.parametrize("secure", [SECURED, OPEN])
def test_a_stranger_without_the_fleets_key_cannot_join(
    procs: Processes, fleet: str, tmp_path: Path, shape: str, secure: bool
) -> None:
    f = Fleet(procs, fleet, shape, secure, ("aqua-0", "aqua-1", "aqua-2"), tmp_path)
    for robot in f.robots:
        f.start(robot)
    chain = {"aqua-0": None, "aqua-1": "aqua-0", "aqua-2": "aqua-1"}
    observer = Tap()
    with ShoreStation(f.options("shore")) as station, open_session(f.options("shore")) as obs:
        entities = observer.listen(obs, fleet)
        wait_for(station, lambda s: s["chain"] == list(chain), 20.0)
        for name, opts in f.strangers().items():
            seen = Tap()
            with open_session(opts) as s:
                mine = seen.listen(s, fleet)
                token = s.liveliness().declare_token(keys.alive(fleet, 0, "evil"))
                for k in range(15):
                    s.put(keys.robot_topic(fleet, "aqua-0", "state"), forged_state("aqua-0", k))
                    s.put(keys.robot_topic(fleet, "aqua-1", "cmd"), forged_cmd("aqua-1", k))
                    time.sleep(0.05)
                hold_chain(station, 1.5, chain)  # aqua-1 still follows aqua-0: "evil" is no predecessor
                links = len(list(s.info.peers_zid())) + len(list(s.info.routers_zid()))
                token.undeclare()
                for e in mine:
                    e.undeclare()
            no_breach(links == 0, f"{name}: linked to {links} nodes of the fleet")
            # It sees nothing of the fleet (its own puts and token come back to it: they cross no link).
            fleet_keys = seen.keys_of(keys.fleet_prefix(fleet), forged=False)
            others = [t for t in seen.tokens if t != keys.alive(fleet, 0, "evil")]
            no_breach(fleet_keys == [] and others == [], f"{name} saw {fleet_keys[:3]} {others[:3]}")
            reached = observer.keys_of(keys.fleet_prefix(fleet), forged=True)
            no_breach(reached == [], f"{name}'s messages reached the fleet: {reached[:3]}")
            no_breach("evil" not in {m.robot for m in station.monitor.roster.members()}, "evil is in the roster")
        for e in entities:
            e.undeclare()
    for robot in f.robots:
        assert procs.stop(robot) == 0, procs.log(robot)[-2000:]


@pytest.mark.parametrize("shape", ["local", "hub"])
@pytest.mark.parametrize("secure", [SECURED, OPEN])
def test_a_robots_key_lets_it_speak_only_as_itself(
    procs: Processes, fleet: str, tmp_path: Path, shape: str, secure: bool
) -> None:
    """aqua-3's key (stolen, or a robot gone bad): its own token and keys work, nothing else does."""
    f = Fleet(procs, fleet, shape, secure, tuple(f"aqua-{i}" for i in range(5)), tmp_path)
    for robot in ("aqua-0", "aqua-1", "aqua-2", "aqua-4"):
        f.start(robot)
    observer = Tap()
    with ShoreStation(f.options("shore")) as station, open_session(f.options("shore")) as obs:
        entities = observer.listen(obs, fleet, "robot/aqua-1/**")
        wait_for(station, lambda s: s["chain"] == ["aqua-0", "aqua-1", "aqua-2", "aqua-4"], 20.0)
        with open_session(f.options("aqua-3")) as s:
            own = s.liveliness().declare_token(keys.alive(fleet, 3, "aqua-3"))
            wait_for(station, lambda snap: pred_of(snap, "aqua-4") == "aqua-3", 5.0)  # its own token: allowed
            bad = [keys.alive(fleet, rank, name) for rank, name in ((0, "evil"), (0, "aqua-3"), (1, "aqua-3"))]
            tokens = [s.liveliness().declare_token(k) for k in bad]
            n = 20
            for k in range(n):
                s.put(keys.robot_topic(fleet, "aqua-1", "state"), forged_state("aqua-1", k, rank=1))
                s.put(keys.robot_topic(fleet, "aqua-1", "cmd"), forged_cmd("aqua-1", k))
                s.put(
                    keys.robot_topic(fleet, "aqua-1", "telemetry"),
                    encode(Telemetry(sender="aqua-1", seq=FORGED + k, t=time.time())),
                )
                # on its own key, claiming to be aqua-2: allowed through, then dropped and counted
                s.put(keys.robot_topic(fleet, "aqua-3", "state"), forged_state("aqua-2", k, rank=2))
                time.sleep(0.05)
            hold_chain(station, 1.5, {"aqua-0": None, "aqua-1": "aqua-0", "aqua-2": "aqua-1", "aqua-4": "aqua-3"})
            roster = {(m.rank, m.robot) for m in station.monitor.roster.members()}
            no_breach(roster.isdisjoint({(0, "evil"), (0, "aqua-3"), (1, "aqua-3")}), f"tokens got through: {roster}")
            reached = observer.keys_of(keys.fleet_prefix(fleet), forged=True)  # on robot/aqua-1/**
            no_breach(reached == [], f"aqua-3 put on {reached[:3]}")

            def counted(snap: dict) -> bool:
                rows = {r["id"]: r for r in snap["robots"]}
                return "aqua-4" in rows and rows["aqua-4"]["invalid_rx"] >= n

            _, snap = wait_for(station, counted, 5.0)  # aqua-4 dropped and counted every one
            assert station.monitor.robots["aqua-3"].invalid >= n  # and so did the shore
            for t in [own, *tokens]:
                t.undeclare()
        for e in entities:
            e.undeclare()
    for robot in ("aqua-0", "aqua-1", "aqua-2", "aqua-4"):
        assert procs.stop(robot) == 0, procs.log(robot)[-2000:]


@pytest.mark.parametrize("shape", ["local", "hub"])
@pytest.mark.parametrize("secure", [SECURED, pytest.param(False, id="unsecured", marks=pytest.mark.slow)])
def test_the_chain_forms_and_relinks_within_the_targets(
    procs: Processes, fleet: str, tmp_path: Path, shape: str, secure: bool
) -> None:
    """The targets of tests/transport/test_chain.py, with TLS and access control on every link (and,
    run with ``-m slow -s``, the same body unsecured, to compare figures of one sitting)."""
    robots = tuple(f"aqua-{i}" for i in range(5))
    f = Fleet(procs, fleet, shape, secure, robots, tmp_path)
    order = list(robots)
    rng = random.Random(20261216)
    rng.shuffle(order)
    for robot in order:
        f.start(robot)
        time.sleep(rng.uniform(0.05, 0.3))
    last_start = time.monotonic()
    shore = ["--secure", str(f.dir)] if secure else f.flags[2:]
    snap = shore_once(fleet, *shore, "--expect", "5", "--timeout", "3")
    took = time.monotonic() - last_start
    assert snap["chain"] == list(robots), (order, snap)
    assert took <= 3.0 + 1.0, f"chain took {took:.2f} s after the last start (includes shore start-up)"
    with ShoreStation(f.options("shore")) as station:
        wait_for(station, lambda s: s["chain"] == list(robots), 10.0)
        procs.procs["aqua-2"].kill()
        t_kill, snap = wait_for(station, lambda s: pred_of(s, "aqua-3") == "aqua-1", 5.0)
        assert t_kill <= 2.0, f"SIGKILL: aqua-3 re-linked after {t_kill:.2f} s"
        f.start("aqua-2")
        t_back, _ = wait_for(station, lambda s: s["chain"] == list(robots), 5.0)
        assert t_back <= 2.0 + 1.0, f"restart: chain whole again after {t_back:.2f} s (incl. process start)"
        t_stop, t_cont = freeze_aqua_2_and_thaw(station, procs.procs["aqua-2"], list(robots))
    print(
        f"{'secured' if secure else 'unsecured'} {shape}: formed {took:.2f} s, SIGKILL {t_kill:.2f} s, SIGSTOP {t_stop:.2f} s, SIGCONT {t_cont:.2f} s"
    )
    for robot in robots:
        assert procs.stop(robot) == 0, procs.log(robot)[-2000:]


@pytest.mark.parametrize("shape", ["local", "hub"])
def test_advanced_pub_sub_history_reaches_a_late_subscriber_through_the_rules(
    fleet: str, tmp_path: Path, shape: str
) -> None:
    """Advanced pub/sub's own keys (``…/@adv/…``: the publisher's cache, its token, heartbeats) pass a
    secured fleet's rules: a shore and a robot that join late get the publisher's history."""
    from zenoh import ext

    port = free_port()
    net = NetworkSettings(shape=shape, hub_endpoint=f"tcp/127.0.0.1:{port}")
    init_fleet(tmp_path / "f", fleet, [("aqua-0", 0), ("aqua-1", 1)], net, simulated=False, now=datetime.now(UTC))
    got: dict[str, list[bytes]] = {"shore": [], "aqua-1": []}
    with ExitStack() as stack:

        def session(node: str):
            return stack.enter_context(
                open_session(NetworkOptions(fleet, identity=load_identity(tmp_path / "f", node)))
            )

        if shape == "hub":
            session("router")
        head = session("aqua-0")
        pub = ext.declare_advanced_publisher(
            head,
            keys.robot_topic(fleet, "aqua-0", "state"),
            cache=ext.CacheConfig(max_samples=100),
            sample_miss_detection=ext.MissDetectionConfig(heartbeat=0.2),
            publisher_detection=True,
        )
        stack.callback(pub.undeclare)
        for i in range(30):
            pub.put(b"m%d" % i)
        time.sleep(0.3)
        for node, key in (
            ("shore", keys.all_robots(fleet, "state")),
            ("aqua-1", keys.robot_topic(fleet, "aqua-0", "state")),
        ):
            sub = ext.declare_advanced_subscriber(
                session(node),
                key,
                lambda s, node=node: got[node].append(s.payload.to_bytes()),
                history=ext.HistoryConfig(detect_late_publishers=True, max_samples=100),
                recovery=ext.RecoveryConfig(heartbeat=True),
                subscriber_detection=True,
            )
            stack.callback(sub.undeclare)
        wait_until(lambda: all(len(v) >= 30 for v in got.values()), 10.0, "the history at both late subscribers")
        for i in range(30, 35):
            pub.put(b"m%d" % i)
        wait_until(lambda: all(len(v) >= 35 for v in got.values()), 5.0, "the live samples after the history")
    for node, samples in got.items():
        assert samples == [b"m%d" % i for i in range(35)], (node, samples)


def test_a_secured_mesh_forms_its_chain_hop_by_hop(procs: Processes, fleet: str, tmp_path: Path) -> None:
    """Robots as routers linked only to their neighbours over mutual TLS; the shore, on the head, sees all."""
    robots = ("aqua-0", "aqua-1", "aqua-2")
    net = NetworkSettings(shape="mesh", base_port=free_port_block(len(robots)))
    init_fleet(
        tmp_path / "f", fleet, [(r, i) for i, r in enumerate(robots)], net, simulated=False, now=datetime.now(UTC)
    )
    for robot in robots:
        config = str(ROOT / "robots" / f"{robot}.toml")
        procs.start(robot, "agent", "--config", config, "--perception", "off", "--secure", str(tmp_path / "f"))
    with ShoreStation(NetworkOptions(fleet, identity=load_identity(tmp_path / "f", "shore"))) as station:
        wait_for(station, lambda s: s["chain"] == list(robots), 15.0)

        def links() -> dict[str, float]:
            return {r: v.state.health["links"] for r, v in station.monitor.robots.items() if v.state is not None}

        wait_for(station, lambda s: links() == {"aqua-0": 1, "aqua-1": 2, "aqua-2": 1}, 5.0)
    for robot in robots:
        assert procs.stop(robot) == 0, procs.log(robot)[-2000:]
