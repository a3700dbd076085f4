"""Build an agent's pipeline from its config: detector, tracker and servo chosen by name."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from convoy.config import RobotConfig, Topology


def pipeline_factory(robot: RobotConfig, config_path: Path, topology: Topology | None) -> Callable[[], Any]:
    """A callable that builds the robot's :class:`~convoy.agent.core.AgentCore` (heavy: loads the model)."""

    def build() -> Any:
        from convoy.agent.core import AgentCore
        from convoy.control.servo import VisualServo
        from convoy.perception.detector import create
        from convoy.perception.tracker import create_tracker

        mission = None
        if robot.role == "leader" and topology is not None and topology.simulation is not None:
            from convoy.sim.mission import Mission

            mission = Mission(topology.simulation.mission, seed=topology.simulation.seed)
        detector = None if robot.role == "leader" else create(robot.detector, config_path.parent)
        return AgentCore(robot, detector, create_tracker(robot.tracker), VisualServo(robot.servo), mission=mission)

    return build
