"""The self-forming chain with real agent processes on loopback (DESIGN §3–4, issue 2)."""

from __future__ import annotations

import random
import signal
import time
from collections.abc import Callable

import pytest

from convoy.shore.station import ShoreStation
from convoy.transport import NetworkOptions
from convoy.wire import State
from tests.conftest import ROOT, Processes, shore_once, wait_until

pytestmark = pytest.mark.zenoh

ROBOTS = [f"aqua-{i}" for i in range(5)]
FULL = ROBOTS


def start_agent(procs: Processes, fleet: str, robot: str, *net: str, prefix: tuple[str, ...] = ()) -> None:
    """A shipped robot's agent with membership and state only (``--perception off``)."""
    config = str(ROOT / "robots" / f"{robot}.toml")
    procs.start(robot, "agent", "--config", config, "--fleet", fleet, "--perception", "off", *net, prefix=prefix)


def wait_for(station: ShoreStation, pred: Callable[[dict], bool], timeout: float) -> tuple[float, dict]:
    """Poll the shore until its snapshot satisfies ``pred``; (seconds it took, that snapshot)."""
    last: dict = {}

    def check() -> dict | None:
        station.poll()
        last["snap"] = station.monitor.snapshot(time.monotonic())
        return last["snap"] if pred(last["snap"]) else None

    try:
        return wait_until(check, timeout, "shore snapshot")
    except AssertionError:
        raise AssertionError(f"not reached within {timeout} s; last snapshot: {last.get('snap')}") from None


def pred_of(snap: dict, robot: str) -> str | None:
    for r in snap["robots"]:
        if r["id"] == robot:
            return r["predecessor"]
    return "absent"


def freeze(station: ShoreStation, proc, until: Callable[[dict], bool], timeout: float) -> tuple[float, float]:
    """SIGSTOP ``proc`` until the shore's snapshot satisfies ``until``, then SIGCONT (always).
    (Seconds the condition took, wall time of the thaw: a state of the robot's sent later is new.)"""
    proc.send_signal(signal.SIGSTOP)
    try:
        took, _ = wait_for(station, until, timeout)
    finally:
        proc.send_signal(signal.SIGCONT)
        thawed = time.time()
    return took, thawed


def freeze_aqua_2_and_thaw(station, proc, full: list[str]) -> tuple[float, float]:
    """SIGSTOP aqua-2: aqua-3 re-links to aqua-1 within 2.5 s; SIGCONT: aqua-2 re-opens its sessions and
    the chain ``full`` is whole, with a state of aqua-2's newer than the freeze, within 2 s."""

    def aqua_2() -> State:
        return station.monitor.robots["aqua-2"].state

    reopens = aqua_2().health["reopens"]
    t_stop, thawed = freeze(station, proc, lambda s: pred_of(s, "aqua-3") == "aqua-1", 6.0)
    assert t_stop <= 2.5, f"SIGSTOP: aqua-3 re-linked after {t_stop:.2f} s"
    # The shore keeps aqua-2's last state: wait for one sent after the thaw.
    t_cont, _ = wait_for(station, lambda s: s["chain"] == full and aqua_2().t > thawed, 5.0)
    assert t_cont <= 2.0, f"SIGCONT: chain whole again after {t_cont:.2f} s"
    assert aqua_2().health["reopens"] == reopens + 1, aqua_2().health  # the freeze was noticed at once
    return t_stop, t_cont


def test_five_agents_in_random_order_form_the_chain(procs: Processes, fleet: str) -> None:
    order = ROBOTS[:]
    rng = random.Random(20261216)  # a fixed shuffle: a failure replays with the same order and gaps
    rng.shuffle(order)
    for robot in order:
        start_agent(procs, fleet, robot)
        time.sleep(rng.uniform(0.05, 0.3))  # staggered starts, part of the scenario
    last_start = time.monotonic()
    snap = shore_once(fleet, "--expect", "5", "--timeout", "3")
    took = time.monotonic() - last_start
    assert snap["chain"] == FULL, (order, snap)
    assert took <= 3.0 + 1.0, f"chain took {took:.2f} s after the last start (includes shore start-up)"
    assert snap["elapsed_s"] <= 3.0
    modes = {r["id"]: r["mode"] for r in snap["robots"]}
    assert modes["aqua-0"] == "leading"
    preds = {r["id"]: r["predecessor"] for r in snap["robots"]}
    assert preds == {"aqua-0": None, "aqua-1": "aqua-0", "aqua-2": "aqua-1", "aqua-3": "aqua-2", "aqua-4": "aqua-3"}
    for robot in ROBOTS:
        assert procs.stop(robot, signal.SIGTERM) == 0, procs.log(robot)


def test_relink_after_kill_freeze_and_restart(procs: Processes, fleet: str) -> None:
    for robot in ROBOTS:
        start_agent(procs, fleet, robot)
    with ShoreStation(NetworkOptions(fleet=fleet)) as station:
        wait_for(station, lambda s: s["chain"] == FULL, 10.0)

        procs.procs["aqua-2"].kill()
        # The shore may hear aqua-3's re-link before aqua-2's token goes: wait for the whole new chain.
        t_kill, _ = wait_for(station, lambda s: s["chain"] == ["aqua-0", "aqua-1", "aqua-3", "aqua-4"], 5.0)
        assert t_kill <= 2.0, f"SIGKILL: aqua-3 re-linked and aqua-2 gone after {t_kill:.2f} s"

        start_agent(procs, fleet, "aqua-2")
        t_back, _ = wait_for(station, lambda s: s["chain"] == FULL, 5.0)
        assert t_back <= 2.0 + 1.0, f"restart: chain whole again after {t_back:.2f} s (incl. process start)"

        freeze_aqua_2_and_thaw(station, procs.procs["aqua-2"], FULL)
    for robot in ROBOTS:
        assert procs.stop(robot) == 0, procs.log(robot)


def test_orphaned_follower_holds_still(procs: Processes, fleet: str) -> None:
    # With perception on: the core is built and ticking, and still every command must be zero.
    procs.start("aqua-3", "agent", "--config", str(ROOT / "robots" / "aqua-3.toml"), "--fleet", fleet)
    with ShoreStation(NetworkOptions(fleet=fleet)) as station:

        def ready() -> bool:
            station.poll()
            view = station.monitor.robots.get("aqua-3")
            return view is not None and view.state is not None and view.state.health.get("perception_ready") == 1.0

        wait_until(ready, 60.0, "aqua-3's perception ready")
        seen = []

        def ten_states() -> bool:
            station.poll()
            state = station.monitor.robots["aqua-3"].state
            if not seen or state.seq != seen[-1].seq:
                seen.append(state)
            return len(seen) >= 10

        wait_until(ten_states, 5.0, "ten states of aqua-3")
    assert {s.mode for s in seen} == {"orphaned"} and {s.predecessor for s in seen} == {None}
    assert all(s.command.is_zero() for s in seen), [s.command for s in seen if not s.command.is_zero()]


def test_two_fleets_never_see_each_other(procs: Processes, fleet: str) -> None:
    other = fleet + "b"
    for robot in ROBOTS[:3]:
        start_agent(procs, fleet, robot)
        procs.start(
            robot + "-b",
            "agent",
            "--config",
            str(ROOT / "robots" / f"{robot}.toml"),
            "--fleet",
            other,
            "--perception",
            "off",
        )
    a = shore_once(fleet, "--expect", "3", "--timeout", "5")
    b = shore_once(other, "--expect", "3", "--timeout", "5")
    assert a["chain"] == b["chain"] == ROBOTS[:3]
    assert len(a["robots"]) == len(b["robots"]) == 3
    # Stop fleet B entirely: fleet A is untouched and B's shore sees nobody.
    for robot in ROBOTS[:3]:
        assert procs.stop(robot + "-b") == 0
    wait_until(lambda: shore_once(other, "--wait", "0.5")["robots"] == [], 5.0, "fleet B gone from its shore")
    assert shore_once(fleet, "--expect", "3", "--timeout", "5")["chain"] == ROBOTS[:3]


@pytest.mark.slow
def test_a_robot_frozen_again_and_again_is_seen_again_by_the_shore_every_time(procs: Processes, fleet: str) -> None:
    """A peer frozen past the link lease must come back for every peer, the shore included.

    Zenoh 1.x can keep a thawed peer's old face state (declarations, key-expression ids) towards a peer
    that already closed the link: the shore then drops its samples as "unknown scope" and never hears
    its liveliness token again. The agent re-opens its session after such a stall.
    """
    robots = ROBOTS[:3]
    for robot in robots:
        start_agent(procs, fleet, robot)
    with ShoreStation(NetworkOptions(fleet=fleet)) as station:
        wait_for(station, lambda s: s["chain"] == robots, 10.0)

        def aqua_2() -> State:
            return station.monitor.robots["aqua-2"].state

        took = []
        for freezes in range(1, 21):
            _, thawed = freeze(station, procs.procs["aqua-2"], lambda s: pred_of(s, "aqua-2") == "absent", 6.0)
            # Back means a state sent after the thaw, not only its token (the shore keeps the last state).
            t_back, _ = wait_for(station, lambda s, thawed=thawed: s["chain"] == robots and aqua_2().t > thawed, 5.0)
            took.append(round(t_back, 2))
            # One re-open per freeze: each was longer than the lease (the shore needs lease + debounce).
            assert aqua_2().health["reopens"] == freezes, (freezes, aqua_2().health)
        print(f"20 freezes: the shore heard aqua-2 again {min(took):.2f}–{max(took):.2f} s after each thaw")
        assert max(took) <= 2.0, took
    for robot in robots:
        assert procs.stop(robot) == 0, procs.log(robot)
