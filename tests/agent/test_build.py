"""One way to build an agent: the networked node and the lockstep simulation build the same core."""

from __future__ import annotations

import threading
import time

import pytest

from convoy.agent.build import build_core, camera_focal, core_builder
from convoy.agent.lockstep import Lockstep
from convoy.agent.node import AgentNode
from convoy.config import load_topology
from convoy.perception.tracker import focal_from_fov
from convoy.sim.oracle import OracleDetector
from convoy.transport import NetworkOptions
from tests.conftest import ROOT


def test_a_90_degree_camera_gives_both_the_node_and_the_lockstep_tracker_its_focal_length(fleet: str) -> None:
    topo = load_topology(ROOT / "topology" / "demo.toml", ["robots.camera.hfov_deg=90"])
    robot, path = topo.robots[1], topo.robot_files[1]
    expected = focal_from_fov(90.0, robot.camera.width / robot.camera.height)
    assert expected != pytest.approx(focal_from_fov(74.0, 4 / 3))

    lockstep = Lockstep.from_topology(topo, detector="oracle")
    assert lockstep.cores[1].tracker.focal == pytest.approx(expected)

    node = AgentNode(robot, NetworkOptions(fleet=fleet), core_builder(robot, path.parent, topo.simulation))
    runner = threading.Thread(target=node.run, daemon=True)
    runner.start()
    try:
        deadline = time.monotonic() + 30.0
        while node.pipeline is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert node.pipeline is not None, "the node's core was not built within 30 s"
        assert node.pipeline.tracker.focal == pytest.approx(expected)
        assert type(node.pipeline.detector) is type(build_core(robot, path.parent).detector)
    finally:
        node.stop.set()
        node.wake.set()
        runner.join(10.0)
    assert not runner.is_alive()


def test_a_leader_runs_the_mission_and_never_looks() -> None:
    topo = load_topology(ROOT / "topology" / "demo.toml")
    leader = core_builder(topo.robots[0], topo.robot_files[0].parent, topo.simulation)()
    assert leader.detector is None and leader.mission is not None
    leader.tick(0.0)
    assert leader.tick(10.0).forward > 0 and leader.mode == "leading"


def test_a_given_detector_replaces_the_configured_one() -> None:
    topo = load_topology(ROOT / "topology" / "demo.toml")
    oracle = OracleDetector(seed=1)
    core = build_core(topo.robots[1], topo.robot_files[1].parent, detector=oracle)
    assert core.detector is oracle
    assert core.tracker.focal == pytest.approx(camera_focal(topo.robots[1].camera))
