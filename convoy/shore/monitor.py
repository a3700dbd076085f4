"""The shore station's picture of a fleet, built from what it hears (pure, clock passed in).

It listens to liveliness (who is alive, at which rank), state (mode, predecessor, 10 Hz) and
telemetry. ``snapshot(now)`` gives the table the dashboard shows and ``--once --format json``
prints: per robot its rank, predecessor, mode, age of the last state, message rate, invalid
messages and the state and telemetry messages lost for good (``missed``: what an outage longer
than the robots' caches took, :mod:`convoy.transport.history`), and the chain from head to tail as
the robots' own predecessor links describe it.

Bounded whatever it hears: it makes a view only for a robot whose liveliness token appeared, counts
samples for any other name in :attr:`FleetMonitor.unknown_rx` instead, and forgets a robot
``forget_after_s`` after its token went (until then its samples still count: what a robot's cache
gives back after an outage may come before its token does). Membership is a
:class:`convoy.membership.Roster` keyed by token key, with the same debounce as the agents'.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

from convoy.membership import Roster
from convoy.wire import State, Telemetry, WireError, decode

RATE_WINDOW_S = 2.0
RATE_MIN_SPAN_S = 1.0  # a burst of late messages is not a rate of thousands per second
FORGET_AFTER_S = 30.0


@dataclass
class RobotView:
    id: str
    rank: int | None = None
    alive: bool = False
    predecessor: str | None = None
    mode: str | None = None
    last_state: float | None = None
    arrivals: deque = field(default_factory=lambda: deque(maxlen=256))
    invalid: int = 0
    invalid_reported: int = 0
    telemetry: Telemetry | None = None
    state: State | None = None
    last_seq: int | None = None
    lost: int = 0
    received: int = 0
    gone_since: float | None = None  # when its token went (None while alive)
    missed: dict[str, int] = field(default_factory=lambda: {"state": 0, "telemetry": 0})

    def rate(self, now: float) -> float:
        """States per second over the last ``RATE_WINDOW_S`` of the robot's own clock (the ``t`` of
        its states), so a burst recovered after an outage counts at the rate it was sent; 0 once
        nothing has been heard for the window."""
        if self.last_state is None or now - self.last_state > RATE_WINDOW_S or len(self.arrivals) < 2:
            return 0.0
        latest = max(self.arrivals)
        recent = [t for t in self.arrivals if latest - t <= RATE_WINDOW_S]
        if len(recent) < 2:
            return 0.0
        return (len(recent) - 1) / max(latest - min(recent), RATE_MIN_SPAN_S)


class FleetMonitor:
    """Feed it samples with :meth:`on_alive` and :meth:`on_sample`; read :meth:`snapshot`."""

    def __init__(self, fleet: str, *, debounce_s: float = 0.0, forget_after_s: float = FORGET_AFTER_S) -> None:
        self.fleet = fleet
        self.robots: dict[str, RobotView] = {}
        self.invalid_unattributed = 0
        self.unknown_rx = 0  # samples on the keys of robots without a live token (not kept)
        self.missed_unattributed = 0  # lost messages the transport reported for no robot we know
        self.errors: dict[str, int] = {}  # exceptions from single samples, by kind (survived)
        self.roster = Roster(debounce_s)
        self.forget_after_s = forget_after_s

    def _sync(self, now: float) -> None:
        """Views follow the roster: alive flags, and departed robots forgotten after ``forget_after_s``."""
        members = {m.robot: m.rank for m in reversed(self.roster.members())}  # lowest rank wins
        for robot in list(self.robots):
            view = self.robots[robot]
            view.alive = robot in members
            if view.alive:
                view.gone_since = None
                continue
            if view.gone_since is None:
                view.gone_since = now
            elif now - view.gone_since >= self.forget_after_s:
                del self.robots[robot]

    def on_alive(self, rank: int, robot: str, alive: bool, key: str | None = None, now: float = 0.0) -> None:
        if alive:
            self.roster.join(rank, robot, key, now)
            self.robots.setdefault(robot, RobotView(robot)).rank = rank
        else:
            self.roster.leave(rank, robot, key, now)
        self._sync(now)

    def expire(self, now: float) -> None:
        """Let the debounce of departed tokens and the forgetting of departed robots run to ``now``."""
        self.roster.expire(now)
        self._sync(now)

    def on_error(self, kind: str) -> None:
        self.errors[kind] = self.errors.get(kind, 0) + 1

    def on_sample(self, robot: str, topic: str, payload: bytes, now: float) -> None:
        view = self.robots.get(robot)
        if view is None:
            self.unknown_rx += 1  # a name with no view (no token yet): counted, never kept (a key spray stays bounded)
            return
        # A robot whose token went keeps its view for forget_after_s: its states recovered after an
        # outage may arrive before its token does, and still count (seq, received).
        if topic == "state":
            try:
                msg = decode(payload, expect=State)
            except WireError:
                view.invalid += 1
                return
            if msg.sender != robot:
                view.invalid += 1
                return
            if view.last_seq is not None and msg.seq > view.last_seq + 1:
                view.lost += msg.seq - view.last_seq - 1
            view.last_seq = msg.seq if view.last_seq is None else max(view.last_seq, msg.seq)
            view.received += 1
            view.rank = msg.rank if view.rank is None else view.rank
            view.mode, view.predecessor = msg.mode, msg.predecessor
            view.invalid_reported = msg.invalid_rx
            view.last_state = now
            view.state = msg
            view.arrivals.append(msg.t)
        elif topic == "telemetry":
            try:
                view.telemetry = decode(payload, expect=Telemetry)  # type: ignore[assignment]
            except WireError:
                view.invalid += 1

    def on_missed(self, robot: str, topic: str, count: int) -> None:
        """The transport reports ``count`` messages of a robot's topic lost for good (beyond its cache)."""
        view = self.robots.get(robot)
        if view is None or topic not in view.missed:
            self.missed_unattributed += count
            return
        view.missed[topic] += count

    def alive_robots(self) -> list[RobotView]:
        return sorted((v for v in self.robots.values() if v.alive), key=lambda v: (v.rank or 0, v.id))

    def chain(self) -> list[str]:
        """Ids from head to tail following the robots' own predecessor links (alive robots only).

        The head is the alive robot of lowest rank that follows nobody; the chain then goes to the
        robot that follows the last one, until none does.
        """
        alive = {v.id: v for v in self.alive_robots() if v.mode is not None}
        heads = [v for v in alive.values() if v.predecessor is None]
        if not heads:
            return []
        head = min(heads, key=lambda v: (v.rank or 0, v.id))
        out, seen = [head.id], {head.id}
        while True:
            nxt = sorted(
                (v for v in alive.values() if v.predecessor == out[-1] and v.id not in seen),
                key=lambda v: (v.rank or 0, v.id),
            )
            if not nxt:
                return out
            out.append(nxt[0].id)
            seen.add(nxt[0].id)

    def snapshot(self, now: float) -> dict[str, Any]:
        self.expire(now)
        robots = [
            {
                "id": v.id,
                "rank": v.rank,
                "predecessor": v.predecessor,
                "mode": v.mode,
                "age_s": round(now - v.last_state, 3) if v.last_state is not None else None,
                "rate_hz": round(v.rate(now), 1),
                "invalid": v.invalid,
                "invalid_rx": v.invalid_reported,
                "missed": dict(v.missed),
            }
            for v in self.alive_robots()
        ]
        return {"fleet": self.fleet, "robots": robots, "chain": self.chain()}
