"""The lockstep harness: a simulated convoy of agent cores and a world, stepped in one process.

The same :class:`~convoy.agent.core.AgentCore` as the networked convoy, built by
:func:`~convoy.agent.build.build_core`, but no network and no wall clock: at each camera period the
leader's core ticks its mission, each follower's camera is rendered, its core steps on the JPEG
bytes (with the robot ahead's command as feed-forward state), and the commands go back into the
world. Deterministic for a given seed. ``convoy sim`` (:mod:`convoy.eval.simulate`), the convoy-view
data generator and the closed-loop tests all step this one harness (with ``workers``, the frames are
rendered and detected in other processes, :mod:`convoy.agent.pool`, and the figures are the same)::

    run = Lockstep.from_topology(topology)
    while run.time < 60.0:
        for frame in run.step():   # one FollowerFrame per follower
            frame.result.track, frame.truth, frame.distance_m
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from convoy.agent.build import build_core
from convoy.agent.core import AgentCore, StepResult
from convoy.agent.pool import DeliveredDetector, DetectorRecipe, FramePool
from convoy.control.servo import AheadState
from convoy.settings import ConfigError
from convoy.sim.oracle import OracleDetector
from convoy.sim.renderer import TargetTruth
from convoy.sim.world import RobotSpec, View, World


@dataclass(frozen=True)
class FollowerFrame:
    """One follower's camera frame in a step: what it saw, what its core decided, and the truth.

    ``truth`` is the robot ahead in this frame (None: out of view), ``distance_m`` the true range
    between the two robots' centres when the frame was taken.
    """

    t: float
    robot: str
    ahead: str
    view: View
    truth: TargetTruth | None
    result: StepResult
    distance_m: float


class Lockstep:
    """A world and its robots' cores (``cores`` head first, one per robot of the world, same order)."""

    def __init__(self, world: World, cores: Sequence[AgentCore], pool: FramePool | None = None) -> None:
        if [c.config.id for c in cores] != list(world.ids):
            raise ValueError(f"cores {[c.config.id for c in cores]} do not match the world's robots {list(world.ids)}")
        self.world = world
        self.cores = tuple(cores)
        self.pool = pool
        self.period = 1.0 / cores[0].config.camera.rate_hz
        self.steps = 0
        for i, core in enumerate(self.cores):
            core.set_context(i > 0)

    @classmethod
    def from_topology(
        cls,
        topology,
        *,
        detector: str | None = None,
        seed: int | None = None,
        feed_forward: bool | None = None,
        workers: int = 0,
    ) -> Lockstep:
        """The convoy of a topology with a ``[simulation]``, every core built as ``convoy agent`` builds it.

        ``detector`` overrides every follower's detector name (``"oracle"``: the true box with noise,
        :class:`~convoy.sim.oracle.OracleDetector`); ``seed`` the simulation's seed; ``feed_forward``
        every robot's ``servo.feedforward.enabled``. ``workers`` > 0 renders the followers' frames
        and runs their detectors in that many processes (:class:`~convoy.agent.pool.FramePool`),
        with the same figures; :meth:`close` stops them.
        """
        sim = topology.simulation
        if sim is None:
            raise ConfigError(f"{topology.source}: has no [simulation] section")
        seed = sim.seed if seed is None else seed
        world = World(sim, [RobotSpec.of(r) for r in topology.robots], seed=seed)
        cores, recipes = [], {}
        for i, (robot, path) in enumerate(zip(topology.robots, topology.robot_files, strict=True)):
            if feed_forward is not None:
                ff = dataclasses.replace(robot.servo.feedforward, enabled=feed_forward)
                robot = dataclasses.replace(robot, servo=dataclasses.replace(robot.servo, feedforward=ff))
            given = None  # a detector other than the configured one: the oracle, or the pool's
            if i > 0 and detector == "oracle":
                given = OracleDetector(seed * 1000 + i)
            elif detector is not None:
                robot = dataclasses.replace(robot, detector=dataclasses.replace(robot.detector, name=detector))
            if i > 0 and workers > 0 and given is None:
                recipes[robot.id] = DetectorRecipe(robot.detector, path.parent)
                given = DeliveredDetector(robot.detector.name)
            cores.append(
                build_core(robot, path.parent, mission=sim.mission if i == 0 else None, seed=seed, detector=given)
            )
        pool = None
        if workers > 0:
            quality = {c.config.id: c.config.camera.jpeg_quality for c in cores}
            followers = [c.config.id for c in cores[1:]]
            pool = FramePool(sim, world.robots, world.seed, recipes, quality, workers=workers, followers=followers)
        return cls(world, cores, pool)

    def close(self) -> None:
        """Stop the frame pool's workers, if any."""
        if self.pool is not None:
            self.pool.close()

    def __enter__(self) -> Lockstep:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def time(self) -> float:
        """Simulated seconds of the steps taken so far."""
        return self.steps * self.period

    def step(self) -> list[FollowerFrame]:
        """One camera period: every core steps once, then the world moves; each follower's frame."""
        t = self.time
        commands = {}
        frames = []
        made = None
        if self.pool is not None:
            made = self.pool.run([self.world.aim(c.config.id) for c in self.cores[1:]], t)  # frames as made
        for i, core in enumerate(self.cores):
            rid = core.config.id
            if i == 0:
                commands[rid] = core.tick(t)
                continue
            ahead = self.cores[i - 1].config.id
            c = commands[ahead]
            core.set_context(True, AheadState(forward=c.forward, yaw_rate=c.yaw_rate, vertical=c.vertical, stamp=t))
            if made is None:
                view = self.world.render(rid)
                data = view.encoded(core.config.camera.jpeg_quality)
            else:
                view, data, dets = next(made)
                if isinstance(core.detector, DeliveredDetector) and dets is not None:
                    core.detector.deliver(t, dets)
            truth = view.ahead(ahead)
            if isinstance(core.detector, OracleDetector):
                core.detector.truth = truth
            result = core.step_encoded(data, t, t)
            commands[rid] = result.command
            a, b = self.world.pose(rid), self.world.pose(ahead)
            frames.append(
                FollowerFrame(t, rid, ahead, view, truth, result, math.dist((a.x, a.y, a.z), (b.x, b.y, b.z)))
            )
        self.world.step(commands, self.period)
        self.steps += 1
        return frames
