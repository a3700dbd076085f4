"""The freeze detector behind the agent's session re-open (convoy.agent.stall)."""

from __future__ import annotations

import time

import pytest

from convoy.agent.stall import StallWatch, frozen_for


class Clocks:
    def __init__(self) -> None:
        self.wall = 100.0
        self.cpu = 5.0

    def advance(self, wall: float, cpu: float = 0.0) -> None:
        self.wall += wall
        self.cpu += cpu


def test_a_late_wake_up_with_no_cpu_is_a_freeze_and_a_busy_or_short_one_is_not() -> None:
    assert frozen_for(1.55, 0.001, 0.05, 0.75) == pytest.approx(1.5)
    assert frozen_for(0.7, 0.0, 0.05, 0.75) is None  # late, but less than the limit
    assert frozen_for(1.55, 1.2, 0.05, 0.75) is None  # the process was busy: Zenoh's threads ran
    assert frozen_for(0.05, 0.0, 0.05, 0.75) is None


def test_take_reports_a_freeze_once_even_before_the_watchs_thread_wakes() -> None:
    clocks = Clocks()
    woken = []
    watch = StallWatch(lambda: clocks.wall, 0.75, cpu_clock=lambda: clocks.cpu, on_stall=lambda: woken.append(1))
    # Not started: no thread, the test's clocks and take() alone.
    clocks.advance(0.04, 0.01)
    assert watch.take() is None
    clocks.advance(2.0, 0.002)  # SIGSTOP for two seconds
    assert watch.take() == pytest.approx(1.95)
    assert watch.take() is None  # cleared
    assert woken == [1]
    clocks.advance(3.0, 2.5)  # a model loading on another thread: late, but busy
    assert watch.take() is None


def test_the_watch_needs_a_period_below_its_limit() -> None:
    with pytest.raises(ValueError, match="below the limit"):
        StallWatch(lambda: 0.0, 0.05, period_s=0.1)


def test_a_running_process_is_never_taken_for_frozen() -> None:
    watch = StallWatch(time.monotonic, 0.3, period_s=0.02).start()
    try:
        time.sleep(0.5)
        assert watch.take() is None
    finally:
        watch.close()
