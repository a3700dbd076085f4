"""Named child processes under one supervisor: start, notice a death, stop them all, collect exit codes.

Used by ``convoy launch``, ``convoy demo``, the transport benchmark and the tests' ``procs`` fixture.
Each child runs in its own session and process group: a Ctrl-C at the terminal reaches only the
supervisor, which then stops every child in order, and a stop signal reaches a child's own
children too. Stopping is SIGINT (a convoy process closes its Zenoh session and exits 0), then
SIGTERM to those still running after ``grace`` seconds, then SIGKILL after ``kill_after`` more;
``forced`` names the children that needed more than the first signal.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path


class Supervisor:
    """Starts named children and guarantees they are all gone when it closes (``with Supervisor() as s:``)."""

    def __init__(self, *, cwd: Path | str | None = None, grace: float = 5.0, kill_after: float = 2.0) -> None:
        self.procs: dict[str, subprocess.Popen] = {}
        self.forced: set[str] = set()
        self.cwd, self.grace, self.kill_after = cwd, grace, kill_after
        self._reported: set[str] = set()

    def start(self, name: str, argv: Sequence[str], *, env: Mapping[str, str] | None = None,
              log: Path | None = None, pipe: bool = False) -> subprocess.Popen:
        """Start ``argv`` as child ``name`` (a name may be reused once its child has exited); ``env`` is added to the environment.

        Its stdout and stderr go to the file ``log`` (created), or with ``pipe`` to ``proc.stdout``
        (both streams, bytes), or else nowhere.
        """
        if name in self.procs and self.procs[name].poll() is None:
            raise ValueError(f"a child named {name!r} is already running")
        self._reported.discard(name)  # a restart under the same name is a new child
        self.forced.discard(name)
        out = open(log, "wb") if log is not None else subprocess.PIPE if pipe else subprocess.DEVNULL
        try:
            proc = subprocess.Popen(list(argv), cwd=self.cwd, env={**os.environ, **(env or {})}, stdout=out,
                                    stderr=subprocess.STDOUT, start_new_session=True)
        finally:
            if log is not None:
                out.close()  # the child holds its own copy
        self.procs[name] = proc
        return proc

    def exited(self) -> dict[str, int]:
        """Children that have exited since the last call (not by :meth:`stop`), with their exit codes."""
        out = {}
        for name, proc in self.procs.items():
            if name not in self._reported and proc.poll() is not None:
                self._reported.add(name)
                out[name] = proc.returncode
        return out

    def watch(self, duration: float = 0.0, interval: float = 0.1) -> Iterator[dict[str, int]]:
        """Yield :meth:`exited` every ``interval`` s until SIGINT or SIGTERM, ``duration`` s (0: no limit) or all exited.

        From the first step on, SIGINT and SIGTERM only end the watch (and a second one during the
        shutdown that follows is ignored), so the caller stops the children in order.
        """
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        t0 = time.monotonic()
        while not stop.is_set():
            yield self.exited()
            if len(self._reported) == len(self.procs):
                break
            if duration and time.monotonic() - t0 >= duration:
                break
            stop.wait(interval)

    def stop(self, name: str, sig: int = signal.SIGINT, grace: float | None = None) -> int:
        """Stop one child with ``sig`` (then SIGTERM, SIGKILL as for :meth:`stop_all`); its exit code."""
        self._reported.add(name)
        return self._stop([name], sig, self.grace if grace is None else grace)[name]

    def stop_all(self) -> dict[str, int]:
        """Stop every child still running (SIGINT, SIGTERM, SIGKILL); every child's exit code, by name."""
        self._stop(list(self.procs), signal.SIGINT, self.grace)
        return {name: proc.returncode for name, proc in self.procs.items()}

    def _stop(self, names: Iterable[str], sig: int, grace: float) -> dict[str, int]:
        left = [n for n in names if self.procs[n].poll() is None]
        for n in left:
            self._signal(n, signal.SIGCONT)  # a frozen child cannot handle the stop signal
        for step, timeout in ((sig, grace), (signal.SIGTERM, self.kill_after), (signal.SIGKILL, None)):
            if not left:
                break
            if step != sig:
                self.forced.update(left)
            for n in left:
                self._signal(n, step)
            deadline = None if timeout is None else time.monotonic() + timeout
            for n in left:
                try:
                    self.procs[n].wait(timeout=None if deadline is None else max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
            left = [n for n in left if self.procs[n].poll() is None]
        return {n: self.procs[n].returncode for n in names}

    def _signal(self, name: str, sig: int) -> None:
        try:
            os.killpg(self.procs[name].pid, sig)
        except (ProcessLookupError, PermissionError):
            pass  # already gone

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()
