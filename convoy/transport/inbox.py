"""A Zenoh callback handler that only queues samples and wakes the owner's loop.

Nodes read subscriptions in their own loop (never work inside Zenoh callbacks: blocking or Zenoh
calls there can deadlock). Channels would make that loop poll; an :class:`Inbox` instead appends
the sample to a deque and sets the owner's :class:`threading.Event`, so the loop sleeps until
something arrives or its next timer is due — idle agents cost next to no CPU and a sample is
handled as soon as it lands. ``try_recv()`` mirrors a Zenoh channel's, so reading code is the same.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any


class Inbox:
    """Queue of received samples; ``maxlen`` makes it a ring (the oldest are dropped, and counted)."""

    def __init__(self, wake: threading.Event | None, maxlen: int | None = None) -> None:
        self._queue: deque = deque(maxlen=maxlen)
        self._wake = wake
        self.dropped = 0  # samples pushed out of a full ring before they were read

    def _item(self, sample: Any) -> Any:
        return sample

    def __call__(self, sample: Any) -> None:  # runs on a Zenoh thread: queue and wake, no Zenoh calls
        if self._queue.maxlen is not None and len(self._queue) >= self._queue.maxlen:
            self.dropped += 1
        self._queue.append(self._item(sample))
        if self._wake is not None:
            self._wake.set()

    def try_recv(self) -> Any | None:
        try:
            return self._queue.popleft()
        except IndexError:
            return None

    def __len__(self) -> int:
        return len(self._queue)


class PayloadInbox(Inbox):
    """A bounded ring of ``(key, payload bytes)`` copied out of each sample on arrival.

    A received Zenoh sample can share the buffer of the whole network batch it came in (up to 64 KB),
    so a ring that holds samples can pin ring-size × 64 KB under a flood or a key spray; copying the
    key and the (small) payload at once lets the batch go. The oldest entries are dropped, and counted.
    """

    def __init__(self, maxlen: int, wake: threading.Event | None = None) -> None:
        super().__init__(wake, maxlen)

    def _item(self, sample: Any) -> tuple[str, bytes]:
        return str(sample.key_expr), sample.payload.to_bytes()
