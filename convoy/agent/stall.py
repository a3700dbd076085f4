"""Noticing that the whole process stood still (SIGSTOP, a paused VM, a suspended laptop).

Zenoh's own threads stop with the process, so its peers stop hearing keep-alives and close their links
to it once the link lease runs out. Zenoh 1.10 can then keep the thawed side's old per-link state
(key-expression ids, declarations) towards a peer that has forgotten it: that peer drops the robot's
samples as "Route data with unknown scope" and never hears its liveliness token again
(eclipse-zenoh/zenoh#980 reports the message). What cures it is a fresh session, so the agent needs
to know that it was frozen, wherever its loop was at the time (in a wait, a publish, or opening a
session). A thread that sleeps a short period and wakes far too late tells it, provided the process
used next to no CPU meanwhile: a thread kept from the interpreter by a busy one (loading a model holds
it for a while) wakes late too, but then Zenoh's threads ran and its links are whole.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

FROZEN_CPU_SHARE = 0.1
"""A late wake-up counts as a freeze only if the process's CPU time grew by less than this share of it."""


def frozen_for(gap_s: float, cpu_s: float, period_s: float, limit_s: float) -> float | None:
    """How long the process stood still, given a sleep of ``period_s`` that took ``gap_s`` on the
    monotonic clock while the process used ``cpu_s`` of CPU (all threads); None below ``limit_s``."""
    late = gap_s - period_s
    if late < limit_s or cpu_s >= FROZEN_CPU_SHARE * gap_s:
        return None
    return late


class StallWatch:
    """A daemon thread that wakes every ``period_s`` on ``clock`` and records a freeze of at least
    ``limit_s`` (:func:`frozen_for`, with ``cpu_clock`` the process's CPU time); ``on_stall`` runs on
    its thread then."""

    def __init__(
        self,
        clock: Callable[[], float],
        limit_s: float,
        cpu_clock: Callable[[], float] = time.process_time,
        period_s: float = 0.05,
        on_stall: Callable[[], None] = lambda: None,
        name: str = "stall-watch",
    ) -> None:
        if not 0.0 < period_s < limit_s:
            raise ValueError(f"stall watch: period {period_s} s must be positive and below the limit {limit_s} s")
        self._clock = clock
        self._cpu_clock = cpu_clock
        self.limit_s = limit_s
        self.period_s = period_s
        self._on_stall = on_stall
        self._lock = threading.Lock()
        self._stall: float | None = None
        self._last, self._cpu_last = clock(), cpu_clock()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> StallWatch:
        self._thread.start()
        return self

    def close(self) -> None:
        self._done.set()
        self._thread.join(1.0)

    def take(self) -> float | None:
        """The longest freeze (seconds) since the last call, or None; clears it. It looks at the clocks
        itself too, so a thread thawed before the watch's own has its freeze at once."""
        self._tick()
        with self._lock:
            stall, self._stall = self._stall, None
        return stall

    def _tick(self) -> None:
        with self._lock:
            now, cpu = self._clock(), self._cpu_clock()
            stall = frozen_for(now - self._last, cpu - self._cpu_last, self.period_s, self.limit_s)
            self._last, self._cpu_last = now, cpu
            if stall is not None:
                self._stall = max(self._stall or 0.0, stall)
        if stall is not None:
            self._on_stall()

    def _run(self) -> None:
        while not self._done.wait(self.period_s):
            self._tick()
