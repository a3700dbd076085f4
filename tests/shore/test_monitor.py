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
