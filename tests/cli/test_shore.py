"""The shore CLI starts fast and never imports torch (it runs on a laptop on the boat)."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time

import pytest

from tests.conftest import ROOT, convoy_argv, shore_once, wait_until


def test_shore_never_imports_torch() -> None:
    code = (
        "import sys; from convoy.cli.main import build_parser; build_parser('shore');"
        "import convoy.shore.station, convoy.shore.monitor, convoy.transport, convoy.wire, convoy.config;"
        "bad = [m for m in ('torch', 'onnxruntime', 'cv2') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.zenoh
def test_shore_once_on_an_empty_fleet_starts_and_answers_fast(fleet: str) -> None:
    # The CPU the command spends is the measure (it is not slowed by other jobs on the machine, as the
    # wall time is): about 0.25 s here; importing torch alone costs about 2 s.
    before, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.monotonic()
    out = subprocess.run(
        convoy_argv("shore", "--fleet", fleet, "--once", "--format", "json", "--wait", "0"),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    took, after = time.monotonic() - t0, resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    assert out.returncode == 0, out.stderr
    assert '"robots": []' in out.stdout
    assert cpu < 0.8, f"shore used {cpu:.2f} s of CPU to start, listen and answer"
    assert took < 5.0, f"shore took {took:.2f} s to start, listen and answer"


@pytest.mark.zenoh
def test_the_dashboards_first_frame_already_shows_the_chain(procs, fleet: str) -> None:
    robots = ["aqua-0", "aqua-1", "aqua-2"]
    for r in robots:
        procs.start(r, "agent", "--config", str(ROOT / "robots" / f"{r}.toml"), "--fleet", fleet, "--perception", "off")
    assert shore_once(fleet, "--expect", "3", "--timeout", "10")["chain"] == robots
    procs.start("shore", "shore", "--fleet", fleet, "--format", "json", "--refresh", "0.5")
    _, first = wait_until(
        lambda: next((ln for ln in procs.log("shore").splitlines() if ln.startswith("{")), None),
        20.0,
        "the shore's first frame",
    )
    assert json.loads(first)["chain"] == robots, first
    assert procs.stop("shore") == 0


def test_zenohs_own_log_lines_never_reach_a_commands_json_output(fleet: str) -> None:
    """Zenoh's native logger writes to file descriptor 1; the CLI points that at stderr."""
    env = {**os.environ, "RUST_LOG": "info"}
    out = subprocess.run(
        convoy_argv("shore", "--fleet", fleet, "--once", "--format", "json", "--wait", "0.3"),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert out.returncode in (0, 1), out.stderr
    assert json.loads(out.stdout)["fleet"] == fleet and out.stdout.count("\n") == 1
    assert "INFO" in out.stderr  # the log lines are still there, on stderr
