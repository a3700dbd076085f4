"""The whole system over Zenoh: world and three agent processes follow for 60 s (issue 5)."""

from __future__ import annotations

import time

import pytest

from convoy.shore.recorder import ConvoyRecorder
from convoy.shore.station import ShoreStation
from convoy.transport import NetworkOptions
from tests.conftest import ROOT, Processes

pytestmark = pytest.mark.zenoh

WEIGHTS = ROOT / "robots" / "weights" / "reduced_yolo.pt"


@pytest.mark.skipif(not WEIGHTS.exists(), reason="the shipped ReducedYOLO weights are not in robots/weights/")
def test_world_and_three_agents_keep_the_robot_ahead_in_view(procs: Processes, fleet: str) -> None:
    topo = ROOT / "topology" / "demo.toml"
    robots = ["aqua-0", "aqua-1", "aqua-2"]
    recorder = ConvoyRecorder(robots)
    with ShoreStation(NetworkOptions(fleet=fleet), recorder) as station:
        procs.start("world", "world", "--topology", str(topo), "--fleet", fleet)
        for r in robots:
            procs.start(
                r,
                "agent",
                "--config",
                str(ROOT / "robots" / f"{r}.toml"),
                "--topology",
                str(topo),
                "--fleet",
                fleet,
                "--log-level",
                "INFO",
            )
        # Wait until both followers report a ready pipeline, then measure 60 s.
        deadline = time.monotonic() + 60
        while True:
            station.poll()
            views = station.monitor.robots
            ready = [
                r
                for r in robots[1:]
                if r in views and views[r].state is not None and views[r].state.health.get("perception_ready")
            ]
            if len(ready) == 2:
                break
            assert time.monotonic() < deadline, {r: procs.log(r)[-500:] for r in robots}
            for name, p in procs.procs.items():
                assert p.poll() is None, procs.log(name)
            time.sleep(0.1)
        recorder.truths.clear()
        recorder.telemetry.clear()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            station.poll()
            time.sleep(0.05)
        station.poll()
        modes = {r: station.monitor.robots[r].mode for r in robots}
    summary = {f["id"]: f for f in recorder.summary()}
    for name, p in procs.procs.items():
        assert p.poll() is None, procs.log(name)
        assert procs.stop(name) == 0, procs.log(name)
    assert modes["aqua-0"] == "leading"
    for f in ("aqua-1", "aqua-2"):
        s = summary[f]
        assert s["in_view"] >= 0.90, summary
        assert s["tracks"] >= 1 and s["longest_track_s"] >= 20, summary
        assert s["mean_distance_m"] < 4.0, summary
