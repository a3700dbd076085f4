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


def test_the_hub_with_body_links_gives_the_world_and_every_agent_the_body_endpoint() -> None:
    import argparse

    from convoy.cli.launch import plan

    args = argparse.Namespace(
        topology=ROOT / "topology" / "hub-3.toml",
        set=["network.telemetry_hz=2", "network.history_s=30"],
        fleet=None,
        duration=0.0,
        perception="auto",
        no_world=False,
        shore=True,
        grace=5.0,
        log_level="INFO",
    )
    children = {c.name: c.argv for c in plan(args)}
    assert list(children) == ["router", "world", "aqua-0", "aqua-1", "aqua-2", "shore"]
    body = ["--body", "tcp/127.0.0.1:7449"]

    def has(argv: list[str], flags: list[str]) -> bool:
        return any(argv[i : i + len(flags)] == flags for i in range(len(argv)))

    assert has(children["world"], body) and has(children["world"], ["--connect", "tcp/127.0.0.1:7447"])
    for robot in ("aqua-0", "aqua-1", "aqua-2"):
        argv = children[robot]
        assert has(argv, body) and has(argv, ["--telemetry-hz", "2"]) and has(argv, ["--history-s", "30"])
        assert has(argv, ["--mode", "client"])
    assert "--body" not in children["shore"]  # the shore has no body: it only listens to the fleet
