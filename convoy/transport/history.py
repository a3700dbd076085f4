"""Telemetry that survives an outage: Zenoh's advanced publisher and subscriber (``zenoh.ext``).

A robot's state and telemetry go out through an *advanced publisher* that keeps its last
``samples`` messages in a cache, numbers them, sends a heartbeat with the last number every
``HEARTBEAT_S`` and announces itself with a liveliness token (under the key's ``@adv`` chunk, which
no ``*``/``**`` of the fleet's own keys matches). A shore's *advanced subscriber* watches those
numbers: after an outage (its link cut, the robot's link cut, a lost message) it asks the
publisher's cache for what it missed and delivers it, in order, before anything newer; what the
cache no longer holds is reported as a *miss* with a count. So after an outage shorter than the
cache the shore has every message, and beyond it it knows how many it lost. Plain subscribers
(the agents' own subscription to the robot ahead) read an advanced publisher like any other.

Checked on 1.10.2 through a fault proxy (``convoy/transport/faults.py``), 10 Hz, link lease 1 s: a
20 s cut of the subscriber's link with a cache of 600 gave every sample (317 of 317), in order,
within a second of the link's return; with a cache of 100 the 101 samples the cache no longer held
were reported as missed (101), and a 5 s cut of the publisher's link came back whole too.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any

DEFAULT_HISTORY_S = 60.0
"""Seconds of state and telemetry a robot caches by default (``network.history_s``, ``--history-s``)."""
HEARTBEAT_S = 1.0
"""How often an advanced publisher repeats its last sequence number (a lost last sample is noticed)."""


def cache_samples(history_s: float, rate_hz: float) -> int:
    """Cache length that covers ``history_s`` seconds of a stream at ``rate_hz`` (at least 1)."""
    if not (math.isfinite(history_s) and history_s > 0 and math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"history_s and rate_hz must be finite and > 0, got {history_s!r}, {rate_hz!r}")
    return max(1, math.ceil(history_s * rate_hz))


def cached_publisher(session: Any, key: str, samples: int, **options: Any) -> Any:
    """An advanced publisher on ``key`` caching its last ``samples`` messages (``options``: encoding,
    priority, congestion control… as for ``declare_publisher``)."""
    from zenoh import ext

    return ext.declare_advanced_publisher(
        session,
        key,
        cache=ext.CacheConfig(samples),
        sample_miss_detection=ext.MissDetectionConfig(heartbeat=HEARTBEAT_S),
        publisher_detection=True,
        **options,
    )


def recovering_subscriber(session: Any, key: str, handler: Callable[[Any], None]) -> Any:
    """An advanced subscriber on ``key`` that recovers missed samples from the publishers' caches."""
    from zenoh import ext

    return ext.declare_advanced_subscriber(
        session,
        key,
        handler,
        # No history query on joining: a shore started mid-dive hears what is new, and does not replay
        # every robot's cache. (A HistoryConfig with max_samples would also cap what a recovery
        # fetches: with max_samples=1, a 5 s cut at 10 Hz left 52 of 89 samples missed; none without.)
        recovery=ext.RecoveryConfig(heartbeat=True),
        subscriber_detection=True,
    )


def source_of(sample: Any) -> str | None:
    """The publishing entity of a sample (session id and entity id), as the key :class:`MissCounter` uses."""
    info = sample.source_info
    return None if info is None else str(info.source_id)


class MissCounter:
    """Misses reported by advanced subscribers, attributed to whatever a source's samples were about.

    Give :meth:`on_miss` to ``subscriber.sample_miss_listener`` (it runs on a Zenoh thread and only
    queues), call :meth:`seen` with each sample's source and a label (e.g. ``(robot, topic)``), and
    :meth:`drain` the misses in the owner's loop.
    """

    def __init__(self) -> None:
        self._labels: dict[str, Any] = {}
        self._pending: deque[tuple[str, int]] = deque()  # appended on a Zenoh thread, popped in the loop

    def on_miss(self, miss: Any) -> None:  # Zenoh thread: append only (deque.append is thread-safe)
        self._pending.append((str(miss.source), int(miss.nb)))

    def seen(self, source: str | None, label: Any) -> None:
        if source is not None:
            self._labels[source] = label

    def drain(self) -> list[tuple[Any, int]]:
        """The misses reported since the last call, as ``(label, count)`` (label None: a source no sample
        was seen from); call from the owner's loop."""
        out = []
        while self._pending:
            source, nb = self._pending.popleft()
            out.append((self._labels.get(source), nb))
        return out
