"""``convoy.process.Supervisor``: children in their own groups, deaths noticed, SIGINT → SIGTERM → SIGKILL."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from convoy.process import Supervisor

# A child that prints "ready", then sleeps; it ignores the signals named in argv[1:].
CHILD = (
    "import signal, sys, time\n"
    "for s in sys.argv[1:]: signal.signal(getattr(signal, s), signal.SIG_IGN)\n"
    "try:\n    print('ready', flush=True)\n    time.sleep(60)\nexcept KeyboardInterrupt:\n    sys.exit(0)\n"
)


def child(*ignore: str) -> list[str]:
    return [sys.executable, "-c", CHILD, *ignore]


def wait_ready(path: Path) -> None:
    deadline = time.monotonic() + 10
    while "ready" not in (path.read_text() if path.exists() else ""):
        assert time.monotonic() < deadline
        time.sleep(0.02)


@pytest.mark.parametrize(
    ("ignore", "code", "forced"),
    [((), 0, False), (("SIGINT",), -signal.SIGTERM, True), (("SIGINT", "SIGTERM"), -signal.SIGKILL, True)],
)
def test_stop_escalates_only_as_far_as_needed(tmp_path: Path, ignore: tuple[str, ...], code: int, forced: bool) -> None:
    with Supervisor(grace=0.5, kill_after=0.5) as sup:
        sup.start("c", child(*ignore), log=tmp_path / "c.log")
        wait_ready(tmp_path / "c.log")
        assert sup.stop_all() == {"c": code}
        assert ("c" in sup.forced) is forced


def test_a_supervisor_that_ignores_sigint_still_stops_its_children_with_it(tmp_path: Path) -> None:
    """Started in the background by a non-interactive shell, a process ignores SIGINT, and its
    children would inherit that: each stop would be forced. They take SIGINT all the same."""
    script = (
        "import signal, sys\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "from convoy.process import Supervisor\n"
        "with Supervisor(grace=5.0) as sup:\n"
        "    proc = sup.start('c', sys.argv[1:], pipe=True)\n"
        "    assert proc.stdout.readline() == b'ready\\n'\n"
        "    print(sup.stop_all(), sorted(sup.forced))\n"
    )
    out = subprocess.run([sys.executable, "-c", script, *child()], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "{'c': 0} []"


def test_a_death_is_reported_once_with_its_code_and_env_reaches_the_child(tmp_path: Path) -> None:
    with Supervisor() as sup:
        sup.start(
            "dies", [sys.executable, "-c", "import os, sys; sys.exit(int(os.environ['CODE']))"], env={"CODE": "3"}
        )
        sup.start("lives", child(), pipe=True)
        assert sup.procs["lives"].stdout.readline() == b"ready\n"
        seen: dict[str, int] = {}
        for exited in sup.watch(duration=10, interval=0.02):
            seen.update(exited)
            if seen:
                break
        assert seen == {"dies": 3}
        assert sup.exited() == {}
        assert sup.stop_all() == {"dies": 3, "lives": 0}


def test_a_frozen_child_is_still_stopped(tmp_path: Path) -> None:
    with Supervisor(grace=2.0) as sup:
        proc = sup.start("frozen", child(), log=tmp_path / "f.log")
        wait_ready(tmp_path / "f.log")
        proc.send_signal(signal.SIGSTOP)
        assert sup.stop("frozen") == 0 and not sup.forced
