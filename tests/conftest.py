"""Shared fixtures: fresh fleet names, free ports, and real `convoy` processes under timeouts."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from convoy.process import Supervisor

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"


def convoy_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "convoy.cli.main", *args]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_port_block(n: int) -> int:
    """A base port such that base..base+n-1 are all free right now."""
    for _ in range(200):
        base = free_port()
        if base + n >= 65000:
            continue
        ok = True
        for p in range(base, base + n):
            with socket.socket() as s:
                try:
                    s.bind(("127.0.0.1", p))
                except OSError:
                    ok = False
                    break
        if ok:
            return base
    raise RuntimeError("no block of free ports")


class Processes:
    """Starts `convoy` subprocesses (logs in ``tmp``) and guarantees they are all gone at teardown."""

    def __init__(self, tmp: Path) -> None:
        self.supervisor = Supervisor(cwd=ROOT, grace=8.0)
        self.procs = self.supervisor.procs
        self.tmp = tmp

    def start(self, name: str, *args: str, env: dict | None = None, prefix: tuple[str, ...] = ()) -> subprocess.Popen:
        """``prefix``: a command to run it under, e.g. ``("ip", "netns", "exec", NS)``."""
        return self.supervisor.start(name, [*prefix, *convoy_argv(*args)], env=env, log=self.tmp / f"{name}.log")

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text(errors="replace")

    def stop(self, name: str, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        rc = self.supervisor.stop(name, sig, timeout)
        if name in self.supervisor.forced:
            raise AssertionError(f"{name} did not exit within {timeout} s of signal {sig}")
        return rc

    def close(self) -> None:
        self.supervisor.stop_all()


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Processes]:
    p = Processes(tmp_path)
    try:
        yield p
    finally:
        p.close()


@pytest.fixture
def fleet() -> str:
    return f"t{uuid.uuid4().hex[:10]}"


def run_convoy(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(convoy_argv(*args), cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def shore_once(fleet: str, *extra: str, timeout: float = 30.0) -> dict:
    out = run_convoy("shore", "--fleet", fleet, "--once", "--format", "json", *extra, timeout=timeout)
    assert out.returncode in (0, 1), out.stderr
    return json.loads(out.stdout)


def wait_until(
    condition: Callable[[], Any], timeout: float, what: str = "condition", interval: float = 0.01
) -> tuple[float, Any]:
    """Poll ``condition()`` until it returns something true; ``(seconds it took, that value)``.

    Tests wait on what they need, never for a fixed time; past ``timeout`` the test fails naming ``what``.
    """
    t0 = time.monotonic()
    while True:
        value = condition()
        if value:
            return time.monotonic() - t0, value
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"{what} not reached within {timeout} s (last: {value!r})")
        time.sleep(interval)
