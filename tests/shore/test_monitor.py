from __future__ import annotations

from convoy.shore.monitor import FleetMonitor
from convoy.wire import State, encode


def _state(robot: str, rank: int, pred: str | None, seq: int = 1, mode: str = "following") -> bytes:
    return encode(State(sender=robot, seq=seq, t=0.0, rank=rank, mode=mode, predecessor=pred))


def test_chain_follows_the_robots_own_links() -> None:
    m = FleetMonitor("f")
    for i, pred in enumerate([None, "a0", "a1", "a2"]):
        m.on_alive(i, f"a{i}", True)
        m.on_sample(f"a{i}", "state", _state(f"a{i}", i, pred), now=1.0)
    assert m.chain() == ["a0", "a1", "a2", "a3"]
    m.on_alive(2, "a2", False)
    assert m.chain() == ["a0", "a1"]  # a3 still says it follows a2 until it re-links
    m.on_sample("a3", "state", _state("a3", 3, "a1", seq=2), now=1.1)
    assert m.chain() == ["a0", "a1", "a3"]


def test_snapshot_counts_invalid_and_lost_messages() -> None:
    m = FleetMonitor("f")
    m.on_alive(0, "a0", True)
    m.on_sample("a0", "state", _state("a0", 0, None, seq=1, mode="leading"), now=1.0)
    m.on_sample("a0", "state", b"\x00garbage", now=1.05)
    m.on_sample("a0", "state", _state("a1", 0, None, seq=2), now=1.06)  # wrong sender for the key
    m.on_sample("a0", "state", _state("a0", 0, None, seq=4, mode="leading"), now=1.1)
    snap = m.snapshot(now=1.5)
    row = snap["robots"][0]
    assert row["invalid"] == 2 and row["mode"] == "leading" and row["age_s"] == 0.4
    assert m.robots["a0"].lost == 2
    assert snap == {"fleet": "f", "robots": [row], "chain": ["a0"]}


def _timed_state(robot: str, seq: int, t: float) -> bytes:
    return encode(State(sender=robot, seq=seq, t=t, rank=0, mode="leading"))


def test_rate_counts_states_on_the_robots_clock_so_a_recovered_burst_is_not_a_spike() -> None:
    m = FleetMonitor("f")
    m.on_alive(0, "a0", True)
    for k in range(20):  # 2 s of states at 10 Hz, as sent
        m.on_sample("a0", "state", _timed_state("a0", k + 1, 100.0 + k / 10), now=1.0 + k / 10)
    assert m.snapshot(now=3.0)["robots"][0]["rate_hz"] == 10.0
    for k in range(20, 220):  # 20 s of states recovered after an outage, all arriving within 0.2 s
        m.on_sample("a0", "state", _timed_state("a0", k + 1, 100.0 + k / 10), now=23.0 + k / 1000)
    assert m.snapshot(now=23.3)["robots"][0]["rate_hz"] == 10.0
    assert m.snapshot(now=30.0)["robots"][0]["rate_hz"] == 0.0  # nothing heard for the window


def test_missed_messages_are_reported_per_robot_and_topic() -> None:
    m = FleetMonitor("f")
    m.on_alive(0, "a0", True)
    m.on_missed("a0", "state", 40)
    m.on_missed("a0", "telemetry", 3)
    m.on_missed("ghost", "state", 5)
    assert m.snapshot(now=1.0)["robots"][0]["missed"] == {"state": 40, "telemetry": 3}
    assert m.missed_unattributed == 5


def test_a_departed_robots_recovered_states_still_count() -> None:
    # After an outage a robot's cache may give back its states before its token returns.
    m = FleetMonitor("f")
    m.on_alive(0, "a0", True, now=0.0)
    m.on_sample("a0", "state", _timed_state("a0", 1, 0.0), now=0.0)
    m.on_alive(0, "a0", False, now=1.0)
    m.on_sample("a0", "state", _timed_state("a0", 2, 0.1), now=2.0)
    assert m.robots["a0"].received == 2 and m.robots["a0"].lost == 0 and m.unknown_rx == 0
    m.on_sample("nobody", "state", _timed_state("nobody", 1, 0.0), now=2.0)
    assert m.unknown_rx == 1 and "nobody" not in m.robots
