"""The one way to build an agent: a robot config in, an :class:`~convoy.agent.core.AgentCore` out.

The networked node, the lockstep simulation, the convoy-view data generator and the tests all build
their cores here, so they cannot disagree: the detector is the one the robot's ``[detector]`` names
(followers only; a leader never looks), the tracker's focal length comes from the robot's
``[camera]`` and nowhere else, the servo is the robot's ``[servo]``, and a leader given a mission
runs it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from convoy.agent.core import AgentCore
from convoy.control.servo import VisualServo
from convoy.perception.detector import create
from convoy.perception.tracker import create_tracker, focal_from_fov
from convoy.sim.mission import Mission
from convoy.sim.settings import CameraSettings, MissionSettings, SimulationSettings
from convoy.types import Box


def camera_focal(camera: CameraSettings) -> tuple[float, float]:
    """The camera's normalised focal lengths ``(f_x, f_y)``, what the tracker needs for ego-motion."""
    return focal_from_fov(camera.hfov_deg, camera.width / camera.height)


def servo_set_point(servo: Any) -> Box:
    """The box the servo steers to (the image centre, its desired area): where the tracker's box returns."""
    side = math.sqrt(servo.desired_area)
    return Box(0.5, 0.5, side, side)


def build_core(
    robot: Any,
    config_dir: Path | str = ".",
    *,
    mission: MissionSettings | None = None,
    seed: int = 0,
    detector: Any | None = None,
) -> AgentCore:
    """The core of ``robot`` (a :class:`convoy.config.RobotConfig`).

    ``config_dir`` is where relative weight paths of ``[detector]`` start (the robot TOML's folder).
    ``detector`` replaces the configured detector of a follower (the simulation's oracle, a test's
    scripted one); a leader has none. ``mission`` with ``seed`` is the leader's script (ignored for a
    follower). Loading the detector may take seconds.
    """
    leader = robot.role == "leader"
    if not leader and detector is None:
        detector = create(robot.detector, Path(config_dir))
    return AgentCore(
        robot,
        None if leader else detector,
        create_tracker(robot.tracker, focal=camera_focal(robot.camera), set_point=servo_set_point(robot.servo)),
        VisualServo(robot.servo),
        mission=Mission(mission, seed=seed) if leader and mission is not None else None,
    )


def core_builder(robot: Any, config_dir: Path | str, simulation: SimulationSettings | None) -> Callable[[], AgentCore]:
    """What ``convoy agent`` hands its node: builds the core later, in the node's background thread
    (the robot joins the fleet at once while its model loads). A leader runs the topology's mission."""
    mission = simulation.mission if simulation is not None else None
    seed = simulation.seed if simulation is not None else 0
    return lambda: build_core(robot, config_dir, mission=mission, seed=seed)
