"""How a networked process stops: SIGINT and SIGTERM end its loop so every entity is undeclared."""

from __future__ import annotations

import signal
import threading
from typing import Any


def install_signal_handlers(stop: threading.Event, *also: threading.Event) -> None:
    """SIGINT and SIGTERM set ``stop`` (and ``also``, e.g. a loop's wake-up event): the loop ends,
    every entity is undeclared, the session closed."""

    def handler(signum: int, _frame: Any) -> None:
        stop.set()
        for event in also:
            event.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
