"""Named child processes under one supervisor (``convoy launch``, ``convoy demo``, the transport bench, tests).

Each child runs in its own session and process group, so a Ctrl-C at the terminal reaches only the
supervisor, which then stops every child in order. Stopping is SIGINT (a convoy process closes its
Zenoh session and exits 0), SIGTERM to those left after ``grace`` s, SIGKILL after ``kill_after`` s
more; ``forced`` names the children that needed more than the first signal.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from pathlib import Path


@contextmanager
def _sigint_reaches_children() -> Iterator[None]:
    """Let children started inside this block take SIGINT, the first stop signal, even where this
    process ignores it.

    A process started in the background by a non-interactive shell (``convoy launch … &``, a CI
    job) ignores SIGINT, and a child inherits an ignored signal across exec: every stop would wait
    ``grace`` s and be forced with SIGTERM. A handled signal is reset to its default at exec, so
    for the spawn SIGINT is handled here (by doing nothing, as ignoring it did).
    """
    if (
        signal.getsignal(signal.SIGINT) is not signal.SIG_IGN
        or threading.current_thread() is not threading.main_thread()
    ):
        yield
        return
    signal.signal(signal.SIGINT, lambda *_: None)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


class Supervisor:
    """Starts named children and makes sure they are all gone when it closes (``with Supervisor() as s:``)."""

    def __init__(self, *, cwd: Path | str | None = None, grace: float = 5.0, kill_after: float = 2.0) -> None:
        self.procs: dict[str, subprocess.Popen] = {}
        self.forced: set[str] = set()
        self.cwd, self.grace, self.kill_after = cwd, grace, kill_after
        self._reported: set[str] = set()

    def start(
        self,
        name: str,
        argv: Sequence[str],
        *,
        env: Mapping[str, str] | None = None,
        log: Path | None = None,
        pipe: bool = False,
    ) -> subprocess.Popen:
        """Start ``argv`` as ``name`` (reusable once that child exited), ``env`` added to the environment.

        Its stdout and stderr go to the file ``log``, or with ``pipe`` to ``proc.stdout`` (bytes), or nowhere.
        """
        if name in self.procs and self.procs[name].poll() is None:
            raise ValueError(f"a child named {name!r} is already running")
        self._reported.discard(name)
        self.forced.discard(name)
        # The child keeps its own copy of the log file; ours is closed at once.
        with (
            open(log, "wb") if log is not None else nullcontext(subprocess.PIPE if pipe else subprocess.DEVNULL) as out,
            _sigint_reaches_children(),
        ):
            self.procs[name] = subprocess.Popen(
                list(argv),
                cwd=self.cwd,
                env={**os.environ, **(env or {})},
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        return self.procs[name]

    def exited(self) -> dict[str, int]:
        """Children that exited since the last call (and not by :meth:`stop`), with their exit codes."""
        out = {n: p.returncode for n, p in self.procs.items() if n not in self._reported and p.poll() is not None}
        self._reported.update(out)
        return out

    def watch(self, duration: float = 0.0, interval: float = 0.1) -> Iterator[dict[str, int]]:
        """Yield :meth:`exited` every ``interval`` s until SIGINT/SIGTERM, ``duration`` s (0: none) or all exited.

        From then on SIGINT and SIGTERM are ignored, so the caller can stop the children in order.
        """
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        t0 = time.monotonic()
        while not stop.is_set():
            yield self.exited()
            if len(self._reported) == len(self.procs) or (duration and time.monotonic() - t0 >= duration):
                break
            stop.wait(interval)

    def stop(self, name: str, sig: int = signal.SIGINT, grace: float | None = None) -> int:
        """Stop one child with ``sig``, then SIGTERM and SIGKILL as needed; its exit code."""
        self._reported.add(name)
        self._stop([name], sig, self.grace if grace is None else grace)
        return self.procs[name].returncode

    def stop_all(self) -> dict[str, int]:
        """Stop every child still running; every child's exit code, by name."""
        self._stop(list(self.procs), signal.SIGINT, self.grace)
        return {name: proc.returncode for name, proc in self.procs.items()}

    def _stop(self, names: list[str], sig: int, grace: float) -> None:
        left = [n for n in names if self.procs[n].poll() is None]
        self._signal(left, signal.SIGCONT)  # a frozen child cannot handle the stop signal
        if left:
            time.sleep(0.05)  # let a child that was frozen run again first: a signal sent at once was sometimes lost
        for step, timeout in ((sig, grace), (signal.SIGTERM, self.kill_after), (signal.SIGKILL, 60.0)):
            self.forced.update(left if step != sig else ())
            self._signal(left, step)
            deadline = time.monotonic() + timeout
            for n in left:
                try:
                    self.procs[n].wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
            left = [n for n in left if self.procs[n].poll() is None]

    def _signal(self, names: list[str], sig: int) -> None:
        for n in names:
            try:
                os.killpg(self.procs[n].pid, sig)
            except (ProcessLookupError, PermissionError):
                pass  # already gone

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()
