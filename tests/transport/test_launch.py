"""`convoy launch` starts a whole topology, prefixes output, reports deaths, stops on SIGINT."""

from __future__ import annotations

import os
import re
import signal
import subprocess

import pytest

from tests.conftest import ROOT, convoy_argv, shore_once, wait_until

pytestmark = pytest.mark.zenoh


def test_launch_local_topology_then_kill_one_and_stop(tmp_path, fleet: str) -> None:
    log = tmp_path / "launch.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            convoy_argv("launch", str(ROOT / "topology" / "local-5.toml"), "--fleet", fleet, "--perception", "off"),
            cwd=ROOT,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        snap = shore_once(fleet, "--expect", "5", "--timeout", "10")
        assert snap["chain"] == [f"aqua-{i}" for i in range(5)]
        text = log.read_text()
        pid = int(re.search(r"started aqua-2 \(pid (\d+)\)", text).group(1))
        os.kill(pid, signal.SIGKILL)
        wait_until(lambda: "aqua-2 exited on its own with code -9" in log.read_text(), 10.0, "launch reporting aqua-2")
        snap = shore_once(fleet, "--wait", "2.5")
        assert snap["chain"] == ["aqua-0", "aqua-1", "aqua-3", "aqua-4"]
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = log.read_text()
    assert rc == 1, text  # one child died with -9
    assert re.search(r"^\[aqua-3\s*\] .*now following aqua-1", text, re.M), text
    assert "all 5 processes stopped (some failed)" in text
