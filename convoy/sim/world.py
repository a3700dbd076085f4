"""The simulated world: robot bodies in a current, stepped in lockstep, and their cameras' views.

::

    world = World(sim_settings, [RobotSpec("aqua-0", 0, "leader", body, camera), ...], seed=1)
    world.step({"aqua-0": Command(forward=0.6)}, dt=0.1)   # commands are held until replaced
    world.pose("aqua-1")                                    # Pose(x, y, z, roll, pitch, yaw, u, v, w, p, q, r)
    view = world.render("aqua-1")                           # View(image, truth, jpeg, stamp)
    view.ahead("aqua-0")                                    # TargetTruth(box, visible_fraction, range_m, contrast) | None

Robots start in a line along +x at ``sim.depth_m``, rank 0 in front at the origin, rank k at
``x = −k·spacing_m`` (plus an optional random sideways jitter), all heading +x. :meth:`World.step`
advances time by ``dt`` with a fixed internal physics step (``1/physics_hz``; the remainder carries
to the next call), under the last command each robot was given; a robot with no new command for
``body.command_timeout_s`` (0.5 s by default) gets the zero command and coasts to a stop.

Determinism: the current's random part, the initial jitter and every frame's noise come from
generators seeded by ``seed`` (the world's, else ``sim.seed``), robot index and frame count, so the
same seed and the same calls give byte-identical frames.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from convoy.sim.currents import Current
from convoy.sim.dynamics import Body, BodyState
from convoy.sim.geometry import CameraPose, Pose, camera_pose
from convoy.sim.renderer import Renderer, Target, TargetTruth, decode_jpeg, encode_jpeg
from convoy.sim.settings import BodySettings, CameraSettings, SimulationSettings
from convoy.sim.water import Water
from convoy.types import Command
from convoy.vocab import ROLES

__all__ = ["RobotSpec", "Shot", "TargetTruth", "View", "World", "decode_jpeg", "encode_jpeg"]


@dataclass(frozen=True)
class RobotSpec:
    """One robot of the world: id, rank (0 = front), role, body and camera settings."""

    id: str
    rank: int
    role: str = "follower"
    body: BodySettings = field(default_factory=BodySettings)
    camera: CameraSettings = field(default_factory=CameraSettings)

    @classmethod
    def of(cls, robot: Any) -> RobotSpec:
        """The world's view of a robot config (anything with ``id``, ``rank``, ``role``, ``body``, ``camera``)."""
        return cls(robot.id, robot.rank, robot.role, robot.body, robot.camera)

    def __post_init__(self) -> None:
        if not self.id:
            raise ValueError("RobotSpec.id must not be empty")
        if self.rank < 0:
            raise ValueError(f"RobotSpec.rank must be ≥ 0, got {self.rank} for {self.id}")
        if self.role not in ROLES:
            raise ValueError(f"RobotSpec.role must be one of {', '.join(ROLES)}, got {self.role!r} for {self.id}")


@dataclass(frozen=True)
class Shot:
    """A camera frame to render: the robot (id and index in the world), its camera's pose, the other
    robots as targets, the world time and the camera's frame count (:meth:`World.aim`)."""

    robot: str
    index: int
    camera: CameraPose
    targets: tuple[Target, ...]
    t: float
    seq: int


@dataclass(frozen=True)
class View:
    """What one robot's camera saw: ``image`` H×W×3 uint8 BGR, ``truth`` for every other robot in
    view (absent when out of view or beyond visibility), ``jpeg`` the encoded frame (``None`` when the
    JPEG effect is off), ``stamp`` the world time of the frame, ``seq`` the camera's frame count."""

    image: np.ndarray
    truth: dict[str, TargetTruth]
    jpeg: bytes | None
    stamp: float
    seq: int

    def encoded(self, jpeg_quality: int) -> bytes:
        """The frame as the camera sends it: the renderer's JPEG, or the image encoded at
        ``jpeg_quality`` where the JPEG effect is off."""
        return self.jpeg if self.jpeg is not None else encode_jpeg(self.image, jpeg_quality)

    def ahead(self, robot_ahead_id: str) -> TargetTruth | None:
        """Ground truth of the given robot (normally the one ranked just ahead), or ``None``."""
        return self.truth.get(robot_ahead_id)


class World:
    """Bodies, currents and cameras of a simulated convoy (see the module docstring)."""

    def __init__(self, sim: SimulationSettings, robots: Sequence[RobotSpec], seed: int | None = None) -> None:
        if not robots:
            raise ValueError("a world needs at least one robot, got none")
        ids = [r.id for r in robots]
        if len(set(ids)) != len(ids):
            raise ValueError(f"robot ids must be unique, got {ids}")
        self.sim = sim
        self.seed = sim.seed if seed is None else int(seed)
        self.robots = tuple(sorted(robots, key=lambda r: (r.rank, r.id)))
        self._index = {r.id: i for i, r in enumerate(self.robots)}
        self.water = Water.of_type(sim.water, sim.turbidity)
        self.current = Current(sim.currents, np.random.default_rng([self.seed, 1]))
        self._h = 1.0 / sim.physics_hz
        self._acc = 0.0
        self._time = 0.0
        init_rng = np.random.default_rng([self.seed, 2])
        self._bodies: list[Body] = []
        for r in self.robots:
            y = float(init_rng.uniform(-1, 1)) * sim.lateral_jitter_m if r.rank > 0 else 0.0
            st = BodyState(position=np.array([-r.rank * sim.spacing_m, y, -sim.depth_m]))
            self._bodies.append(Body(r.body, st))
        # a body's centre stays half its height (about 0.2 m for Aqua) above the sea floor
        self._floor_z = [-sim.floor_depth_m + 0.2 * r.body.scale for r in self.robots]
        self._held = [Command.zero() for _ in self.robots]
        self._last_cmd = [-math.inf for _ in self.robots]
        self._frames = [0 for _ in self.robots]
        self._renderers: dict[CameraSettings, Renderer] = {}

    @property
    def time(self) -> float:
        """Seconds of simulated time since the world was made."""
        return self._time

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(r.id for r in self.robots)

    def _i(self, robot_id: str) -> int:
        try:
            return self._index[robot_id]
        except KeyError:
            raise KeyError(f"no robot {robot_id!r} in this world; robots: {', '.join(self.ids)}") from None

    def step(self, commands: Mapping[str, Command], dt: float) -> None:
        """Advance by ``dt`` s, first taking the new ``commands`` (robot id → command; others hold theirs)."""
        if not (dt >= 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a finite number ≥ 0, got {dt}")
        for rid, cmd in commands.items():
            i = self._i(rid)
            self._held[i] = cmd
            self._last_cmd[i] = self._time
        self._acc += dt
        n = int(self._acc / self._h + 1e-9)
        self._acc -= n * self._h
        t = self._time
        for k in range(n):
            tk = t + k * self._h
            self.current.step(self._h)
            for i, body in enumerate(self._bodies):
                timeout = self.robots[i].body.command_timeout_s
                cmd = self._held[i] if tk - self._last_cmd[i] <= timeout + 1e-9 else Command.zero()
                depth = -float(body.state.position[2])
                body.step(cmd, self._h, self.current.velocity(depth))
                body.keep_between(self._floor_z[i], 0.0)
        self._time = t + dt

    def pose(self, robot_id: str) -> Pose:
        """The robot's pose and body velocities now."""
        return self._bodies[self._i(robot_id)].pose()

    def poses(self) -> dict[str, Pose]:
        """Every robot's pose, by id."""
        return {r.id: b.pose() for r, b in zip(self.robots, self._bodies, strict=True)}

    def renderer(self, robot_id: str) -> Renderer:
        """The renderer of a robot's camera (shared by robots with equal camera settings)."""
        cam = self.robots[self._i(robot_id)].camera
        r = self._renderers.get(cam)
        if r is None:
            s = self.sim
            r = Renderer(
                cam,
                self.water,
                background=s.background,
                effects=s.effects,
                floor_depth=s.floor_depth_m,
                seed=self.seed,
                visibility_contrast=s.visibility_contrast,
            )
            self._renderers[cam] = r
        return r

    def targets(self, exclude: str | None = None) -> list[Target]:
        """Every robot (but ``exclude``) as a renderer target, each with its own gait phase."""
        robots = enumerate(zip(self.robots, self._bodies, strict=True))
        return [Target(r.id, b.pose(), r.body, gait_phase=1.3 * i) for i, (r, b) in robots if r.id != exclude]

    def aim(self, robot_id: str) -> Shot:
        """What the robot's camera frame now needs, everything :meth:`expose` takes (the camera's pose,
        the robots in the scene, the time, the frame's count); counts the frame."""
        i = self._i(robot_id)
        spec, body = self.robots[i], self._bodies[i]
        wobble = spec.body.wobble(self._time, 1.3 * i)
        cam = camera_pose(body.pose(), spec.camera.mount_offset, spec.camera.mount_pitch_deg, wobble)
        seq = self._frames[i]
        self._frames[i] += 1
        return Shot(robot_id, i, cam, tuple(self.targets(exclude=robot_id)), self._time, seq)

    def expose(self, shot: Shot) -> View:
        """The frame of a :meth:`aim`: a pure function of the shot and the world's settings and seed, so
        a replica of this world (same settings, robots and seed) in another process gives the same bytes."""
        rng = np.random.default_rng([self.seed, 3, shot.index, shot.seq])
        out = self.renderer(shot.robot).render(shot.camera, list(shot.targets), shot.t, rng)
        return View(out.image, out.truth, out.jpeg, shot.t, shot.seq)

    def render(self, robot_id: str) -> View:
        """The robot's camera frame now, with ground truth of the other robots."""
        return self.expose(self.aim(robot_id))
