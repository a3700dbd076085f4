"""Perception off the node's loop: one worker thread that always takes the newest frame.

Decoding and detection take milliseconds on a good frame and, unchecked, seconds on a hostile one;
the node's loop must meanwhile keep publishing state and commands at 10 Hz. The loop hands each
frame to :meth:`PerceptionWorker.submit`, which keeps only the newest waiting job (a ring of one:
a job not yet started is replaced and counted in :attr:`dropped`); the worker thread runs jobs one
at a time and hands results back through the handler it was given. Any exception a job raises is
passed to ``on_error`` and the worker goes on with the next one.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


class PerceptionWorker:
    """A thread running ``handle(job)`` on the newest submitted job; ``close()`` stops it."""

    def __init__(self, name: str, handle: Callable[[Any], None], on_error: Callable[[Exception], None]) -> None:
        self._handle = handle
        self._on_error = on_error
        self._cond = threading.Condition()
        self._job: Any = None
        self._closed = False
        self.dropped = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Any) -> None:
        """Queue ``job``, replacing (and counting) one that has not started yet. Never blocks for long."""
        with self._cond:
            if self._job is not None:
                self.dropped += 1
            self._job = job
            self._cond.notify()

    def close(self, timeout: float = 2.0) -> None:
        """Stop after the job in progress (waits at most ``timeout`` s for it)."""
        with self._cond:
            self._closed = True
            self._job = None
            self._cond.notify()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._job is None and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                job, self._job = self._job, None
            try:
                self._handle(job)
            except Exception as exc:  # one bad frame must not end perception
                self._on_error(exc)
