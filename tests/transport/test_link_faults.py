"""Faults on demand (issue 15): links cut, a shore outage and an acoustic budget, through the fault proxy.

The hub shape of ``topology/hub-3.toml``: a router, the world, three agents as clients of the router
(their *fleet links*) and each agent's camera and commands on its own *body link* straight to the
world. A link under test goes through a :class:`~convoy.transport.faults.FaultProxy` in this
process. The shore is a :class:`~convoy.shore.station.ShoreStation` here too, so the test reads what
it hears (its recovering subscribers included). The mesh shape gets a cut hop of its own.
"""

from __future__ import annotations

import contextlib
import signal
import socket
import time
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field

import pytest

from convoy.shore.recorder import ConvoyRecorder
from convoy.shore.station import ShoreStation
from convoy.transport import NetworkOptions
from convoy.transport.faults import FaultProxy
from convoy.wire import State, decode
from tests.conftest import ROOT, Processes, free_port, free_port_block, wait_until
from tests.transport.test_chain import start_agent

pytestmark = pytest.mark.zenoh

TOPOLOGY = ROOT / "topology" / "hub-3.toml"
WEIGHTS = ROOT / "robots" / "weights" / "reduced_yolo.pt"
ROBOTS = ["aqua-0", "aqua-1", "aqua-2"]
PREDECESSORS = {"aqua-0": None, "aqua-1": "aqua-0", "aqua-2": "aqua-1"}
needs_weights = pytest.mark.skipif(not WEIGHTS.exists(), reason="the shipped ReducedYOLO weights are missing")


@contextlib.contextmanager
def hard_timeout(seconds: float) -> Iterator[None]:
    """Fail the test (its processes are stopped by the ``procs`` fixture) if it runs past ``seconds``."""

    def expired(*_: object) -> None:
        raise TimeoutError(f"the test ran past its hard timeout of {seconds:.0f} s")

    old = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _accepts(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


@dataclass
class Fleet:
    """A running fleet: the shore station, its recorder, the proxies by link name, and a tap on every
    state the shore heard (in arrival order, recovered ones included)."""

    station: ShoreStation
    recorder: ConvoyRecorder
    proxies: dict[str, FaultProxy]
    states: dict[str, list[State]] = field(default_factory=lambda: defaultdict(list))

    def snapshot(self) -> dict:
        self.station.poll()
        return self.station.monitor.snapshot(time.monotonic())

    def watch(self, seconds: float, every: float = 0.05) -> list[tuple[float, dict]]:
        """Shore snapshots every ``every`` seconds for ``seconds``: (time.time(), snapshot)."""
        out = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            out.append((time.time(), self.snapshot()))
            time.sleep(every)
        return out

    def wait_chain(self, timeout: float) -> float:
        """Seconds until the shore's chain is ROBOTS (fails past ``timeout``)."""
        took, _ = wait_until(lambda: self.snapshot()["chain"] == ROBOTS, timeout, "the whole chain", interval=0.02)
        return took


def _tap(fleet: Fleet) -> None:
    """Record every state the shore's monitor is given (a spy on the real monitor: it still gets them all)."""
    monitor = fleet.station.monitor
    hear = monitor.on_sample

    def on_sample(robot: str, topic: str, payload: bytes, now: float) -> None:
        if topic == "state":
            with contextlib.suppress(Exception):
                fleet.states[robot].append(decode(payload, expect=State))
        hear(robot, topic, payload, now)

    monitor.on_sample = on_sample  # type: ignore[method-assign]


@contextlib.contextmanager
def hub_fleet(
    procs: Processes, fleet: str, *, through: tuple[str, ...], perception: bool = True, agent_args: tuple[str, ...] = ()
) -> Iterator[Fleet]:
    """Router, world (with perception) and three agents of hub-3; the links named in ``through``
    (robot ids and/or ``"shore"``) go through a fault proxy each. Yields once the chain is whole
    (and, with perception, both followers' pipelines are ready)."""
    hub_port, body_port = free_port(), free_port()
    hub, body = f"tcp/127.0.0.1:{hub_port}", f"tcp/127.0.0.1:{body_port}"
    procs.start("router", "router", "--listen", hub)
    wait_until(lambda: _accepts(hub_port), 20.0, "the router listening", interval=0.05)
    with contextlib.ExitStack() as stack:
        proxies = {name: stack.enter_context(FaultProxy(("127.0.0.1", hub_port), seed=15)) for name in through}
        if perception:
            world = ["world", "--topology", str(TOPOLOGY), "--fleet", fleet, "--mode", "client", "--connect", hub]
            procs.start("world", *world, "--body", body)
        for robot in ROBOTS:
            endpoint = proxies[robot].endpoint if robot in proxies else hub
            net = ("--mode", "client", "--connect", endpoint, "--body", body, *agent_args)
            if perception:
                config = str(ROOT / "robots" / f"{robot}.toml")
                procs.start(robot, "agent", "--config", config, "--topology", str(TOPOLOGY), "--fleet", fleet, *net)
            else:
                start_agent(procs, fleet, robot, *net)
        shore = proxies["shore"].endpoint if "shore" in proxies else hub
        recorder = ConvoyRecorder(ROBOTS)
        station = stack.enter_context(
            ShoreStation(NetworkOptions(fleet=fleet, mode="client", connect=(shore,)), recorder if perception else None)
        )
        running = Fleet(station, recorder, proxies)
        _tap(running)

        def up() -> bool:
            views = station.monitor.robots
            ready = all(
                r in views and views[r].state is not None and views[r].state.health.get("perception_ready")
                for r in ROBOTS[1:]
            )
            for name, p in procs.procs.items():
                assert p.poll() is None, procs.log(name)[-2000:]
            return running.snapshot()["chain"] == ROBOTS and (ready or not perception)

        wait_until(up, 90.0, "the fleet up", interval=0.1)
        yield running


def _in_view(recorder: ConvoyRecorder, follower: str, ahead: str, t0: float, t1: float) -> tuple[float, int]:
    """Share of ``follower``'s camera frames in [t0, t1] with ``ahead`` in view (the world's truth), and their count."""
    frames = [m for m in recorder.truths if t0 <= m.t <= t1 and follower in m.observers]
    seen = [m for m in frames if any(b.observer == follower and b.target == ahead for b in m.boxes)]
    return len(seen) / max(1, len(frames)), len(frames)


@pytest.mark.slow
@needs_weights
def test_a_follower_whose_fleet_link_is_cut_for_30_s_follows_by_sight_and_rejoins_within_2_s(
    procs: Processes, fleet: str
) -> None:
    with hard_timeout(240), hub_fleet(procs, fleet, through=("aqua-2",)) as run:
        run.watch(3.0)
        run.recorder.truths.clear()
        t_cut = time.time()
        run.proxies["aqua-2"].cut()
        during = run.watch(30.0)
        t_back = time.time()
        run.proxies["aqua-2"].restore()
        rejoin_s = run.wait_chain(10.0)
        run.watch(3.0)  # aqua-2's telemetry of the cut comes back from its cache meanwhile
        in_view, frames = _in_view(run.recorder, "aqua-2", "aqua-1", t_cut, t_back)
        tele = sorted(
            (m for (r, stamp), m in run.recorder.telemetry.items() if r == "aqua-2" and t_cut <= stamp <= t_back),
            key=lambda m: m.frame_stamp,
        )
        unlinked = [m for m in tele if m.frame_stamp >= t_cut + 3.0]  # lease 1 s + debounce 0.5 s, then relink
        by_sight = sum(m.mode == "following-by-sight" for m in unlinked) / max(1, len(unlinked))
        tracked = sum(m.track is not None for m in tele) / max(1, len(tele))
        stats = run.recorder.stats()["aqua-2"].summary()
        print(
            f"aqua-2's link cut for {t_back - t_cut:.1f} s: aqua-1 in view {in_view:.1%} of {frames} frames, "
            f"telemetry of the cut recovered {len(tele)}, tracked {tracked:.1%}, following-by-sight "
            f"{by_sight:.1%} after the first 3 s, mean distance {stats['mean_distance_m']} m; "
            f"chain whole {rejoin_s:.2f} s after the link's return"
        )
        gone = [snap["chain"] for t, snap in during if t >= t_cut + 3.0]
        assert gone and all(c == ["aqua-0", "aqua-1"] for c in gone), gone[:5]  # the shore saw the cut
        for _, snap in during:  # the rest of the chain never noticed
            preds = {r["id"]: r["predecessor"] for r in snap["robots"]}
            assert preds.get("aqua-1") == "aqua-0", snap
        assert in_view >= 0.95 and frames >= 150  # the world renders 15 fps unloaded, fewer on a busy machine
        assert rejoin_s <= 2.0
        assert len(tele) >= 0.9 * frames and tracked >= 0.95 and by_sight >= 0.95
        assert stats["mean_distance_m"] < 3.0
    for name in procs.procs:
        assert procs.stop(name) == 0, procs.log(name)[-2000:]


@pytest.mark.slow
@needs_weights
def test_a_20_s_shore_outage_leaves_every_agent_untouched_and_the_shore_recovers_every_state(
    procs: Processes, fleet: str
) -> None:
    with hard_timeout(240), hub_fleet(procs, fleet, through=("shore",)) as run:
        run.watch(2.0)
        t_cut = time.time()
        run.proxies["shore"].cut()
        time.sleep(20.0)
        t_back = time.time()
        run.proxies["shore"].restore()
        run.wait_chain(10.0)
        run.watch(4.0)
        views = run.station.monitor.robots
        outage: dict[str, list[State]] = {}
        for robot in ROBOTS:
            states = run.states[robot]
            seqs = [s.seq for s in states]
            # Every state from the first heard to the last, each once, in order: nothing of the outage lost.
            assert seqs == list(range(seqs[0], seqs[-1] + 1)), robot
            outage[robot] = [s for s in states if t_cut <= s.t <= t_back]
            assert views[robot].missed == {"state": 0, "telemetry": 0}, views[robot].missed
        print(
            f"shore cut for {t_back - t_cut:.1f} s: states of the outage recovered (by seq, none missing) "
            + ", ".join(f"{r} {len(outage[r])}" for r in ROBOTS)
        )
        for robot in ROBOTS:
            states = outage[robot]
            assert len(states) >= 190, (robot, len(states))  # 10 Hz for 20 s
            assert {s.predecessor for s in states} == {PREDECESSORS[robot]}
            assert {s.mode for s in states} == ({"leading"} if robot == "aqua-0" else {"following"})
            assert len({s.health["relinks"] for s in states}) == 1  # no re-link during the outage
        for follower in ROBOTS[1:]:  # and every telemetry message of the outage, tracking all along
            frames = sorted(
                (m for (r, stamp), m in run.recorder.telemetry.items() if r == follower and t_cut <= stamp <= t_back),
                key=lambda m: m.seq,
            )
            seqs = [m.seq for m in frames]
            assert len(frames) >= 100 and seqs == list(range(seqs[0], seqs[-1] + 1)), (follower, len(frames))
            assert sum(m.track is not None for m in frames) >= 0.95 * len(frames)
    for name in procs.procs:
        assert procs.stop(name) == 0, procs.log(name)[-2000:]


def test_an_outage_longer_than_the_cache_is_counted_as_missed(procs: Processes, fleet: str) -> None:
    # 2 s of cache, 6 s of outage: 4 s of each robot's 10 Hz states are gone for good, and the shore says so.
    with (
        hard_timeout(120),
        hub_fleet(procs, fleet, through=("shore",), perception=False, agent_args=("--history-s", "2")) as run,
    ):
        run.watch(1.0)
        before = {r: run.states[r][-1].seq for r in ROBOTS}
        run.proxies["shore"].cut()
        time.sleep(6.0)
        run.proxies["shore"].restore()
        run.wait_chain(10.0)
        run.watch(3.0)
        snap = run.snapshot()
    rows = {r["id"]: r for r in snap["robots"]}
    for robot in ROBOTS:
        seqs = [s.seq for s in run.states[robot] if s.seq > before[robot]]
        gap = seqs[-1] - before[robot] - len(seqs)  # states never heard
        missed = rows[robot]["missed"]["state"]
        print(f"{robot}: {gap} states never heard, shore's JSON says missed {missed}")
        assert 25 <= gap <= 50 and missed == gap == run.station.monitor.robots[robot].lost


def test_a_cut_mesh_hop_cuts_off_the_robots_behind_it_and_the_shore_recovers_their_states(
    procs: Processes, fleet: str
) -> None:
    # Mesh: aqua-0 ← aqua-1 ← aqua-2 (routers, each connecting to the robot ahead); the shore is a client
    # of the head. aqua-2's hop to aqua-1 goes through the proxy: cut, the shore loses aqua-2 (only
    # reachable through it) and aqua-2 loses the fleet; back, the chain is whole and the shore gets
    # every state aqua-2 sent meanwhile from aqua-2's cache.
    with hard_timeout(120), contextlib.ExitStack() as stack:
        base = free_port_block(3)
        hop = stack.enter_context(FaultProxy(("127.0.0.1", base + 1)))
        for i, robot in enumerate(ROBOTS):
            net = ["--mode", "router", "--listen", f"tcp/127.0.0.1:{base + i}"]
            if i:
                net += ["--connect", hop.endpoint if robot == "aqua-2" else f"tcp/127.0.0.1:{base + i - 1}"]
            start_agent(procs, fleet, robot, *net)
        station = stack.enter_context(
            ShoreStation(NetworkOptions(fleet=fleet, mode="client", connect=(f"tcp/127.0.0.1:{base}",)))
        )
        run = Fleet(station, ConvoyRecorder(ROBOTS), {"hop": hop})
        _tap(run)
        run.wait_chain(20.0)
        t_cut = time.time()
        hop.cut()
        during = run.watch(5.0)
        t_back = time.time()
        hop.restore()
        rejoin_s = run.wait_chain(10.0)
        run.watch(2.0)
    seqs = [s.seq for s in run.states["aqua-2"]]
    outage = [s for s in run.states["aqua-2"] if t_cut + 2.0 <= s.t <= t_back]
    print(
        f"mesh hop cut {t_back - t_cut:.1f} s: chain whole {rejoin_s:.2f} s after; aqua-2 states recovered {len(outage)}"
    )
    assert [snap["chain"] for t, snap in during if t >= t_cut + 2.0][-1] == ["aqua-0", "aqua-1"]
    assert rejoin_s <= 2.0
    assert seqs == list(range(seqs[0], seqs[-1] + 1))
    assert len(outage) >= 25 and {s.mode for s in outage} == {"orphaned"} and {s.predecessor for s in outage} == {None}
    for robot in ROBOTS:
        assert procs.stop(robot) == 0, procs.log(robot)[-2000:]


ACOUSTIC = {"delay_s": 0.2, "rate_bps": 64_000}


@pytest.mark.slow
@needs_weights
@pytest.mark.parametrize("telemetry_hz", [2.0, 0.0], ids=["telemetry-2Hz", "telemetry-every-frame"])
def test_an_acoustic_budget_200_ms_and_64_kbit_on_every_robots_link_for_60_s(
    procs: Processes, fleet: str, telemetry_hz: float
) -> None:
    args = ("--telemetry-hz", f"{telemetry_hz:g}")
    with hard_timeout(300), hub_fleet(procs, fleet, through=tuple(ROBOTS), agent_args=args) as run:
        for proxy in run.proxies.values():
            proxy.set(**ACOUSTIC)
        views = run.station.monitor.robots
        heard = {r: len(run.states[r]) for r in ROBOTS}
        relinks = {r: views[r].state.health["relinks"] for r in ROBOTS}
        sent = {r: run.proxies[r].stats().bytes_up for r in ROBOTS}
        during, ages = [], []  # shore snapshots; how old the shore's newest state of the stalest robot is
        end = time.monotonic() + 60.0
        while time.monotonic() < end:
            during.append((time.time(), run.snapshot()))
            ages.append(max(during[-1][0] - views[r].state.t for r in ROBOTS))
            time.sleep(0.05)
        seconds = during[-1][0] - during[0][0]
        rates = {r: (len(run.states[r]) - heard[r]) / seconds for r in ROBOTS}
        wrong = sum(snap["chain"] != ROBOTS for _, snap in during) / len(during)
        uplink = {r: (run.proxies[r].stats().bytes_up - sent[r]) * 8 / seconds / 1000 for r in ROBOTS}
        modes = [m.mode for r in ROBOTS[1:] for m in run.states[r][heard[r] :]]
        following = sum(m == "following" for m in modes) / max(1, len(modes))
        print(
            f"acoustic link (200 ms, 64 kbit/s), telemetry {telemetry_hz:g} Hz (0: every frame), {seconds:.0f} s: "
            f"chain wrong {wrong:.1%} of {len(during)} samples; state rate at the shore "
            + ", ".join(f"{r} {rates[r]:.2f} Hz" for r in ROBOTS)
            + f"; newest state's age at the shore: first 10 s ≤ {max(ages[:200]):.2f} s, last 10 s ≤ "
            f"{max(ages[-200:]):.2f} s; uplinks "
            + ", ".join(f"{uplink[r]:.1f}" for r in ROBOTS)
            + f" kbit/s; followers following {following:.1%}; re-links "
            + str({r: views[r].state.health["relinks"] - relinks[r] for r in ROBOTS})
        )
        if telemetry_hz:  # within the budget: the chain holds, every state arrives, fresh
            assert wrong == 0 and all(views[r].state.health["relinks"] == relinks[r] for r in ROBOTS)
            assert all(rate >= 9.5 for rate in rates.values()) and max(ages) <= 1.5
            assert following >= 0.95
        else:  # over it (72 kbit/s of telemetry alone): the uplinks fill and the shore falls behind
            assert max(uplink.values()) >= 60 and max(ages) > 2.0
    for name in procs.procs:
        assert procs.stop(name) == 0, procs.log(name)[-2000:]


def test_connections_dropped_at_random_barely_move_the_chain_and_lose_no_state(procs: Processes, fleet: str) -> None:
    # aqua-2's link closed at random about once every 2 s for 20 s: each time Zenoh reconnects within
    # its retry period, the roster's debounce rides the token's absence out, and the shore gets every
    # state back from aqua-2's cache.
    with hard_timeout(120), hub_fleet(procs, fleet, through=("aqua-2",), perception=False) as run:
        run.proxies["aqua-2"].set(drop_per_s=0.5)
        during = run.watch(20.0)
        run.proxies["aqua-2"].set(drop_per_s=0.0)
        run.wait_chain(10.0)
        run.watch(2.0)
        dropped = run.proxies["aqua-2"].stats().dropped
    wrong = sum(snap["chain"] != ROBOTS for _, snap in during) / len(during)
    seqs = [s.seq for s in run.states["aqua-2"]]
    print(f"aqua-2's link dropped {dropped} times in 20 s: chain wrong {wrong:.1%} of {len(during)} samples")
    assert dropped >= 4
    assert seqs == list(range(seqs[0], seqs[-1] + 1))
    assert wrong <= 0.1
    for robot in ROBOTS:
        assert procs.stop(robot) == 0, procs.log(robot)[-2000:]
