"""The world process: the simulated ocean on the network, speaking only the hardware keys.

``convoy world --topology T`` steps a :class:`convoy.sim.world.World` in real time (or ``--rate``
times faster), renders each robot's camera at its frame rate and publishes the JPEG on
``robot/<id>/camera``, applies the newest command from each ``robot/<id>/cmd``, and publishes
poses and ground-truth boxes on ``sim/truth`` (which agents never read). Invalid commands are
counted and dropped; a robot whose agent is silent coasts to a stop (the body's command timeout).
The clock is injected, so the same loop runs in tests with a fake clock.

With ``body`` (:func:`convoy.transport.body_network`, side ``world``) the camera frames and the
commands go over a second session that listens for the robots' body links, apart from the fleet
network where the truth goes: the world plays every robot's on-board hardware, so a robot whose
fleet link is cut still sees and steers.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from convoy.sim.settings import SimulationSettings
from convoy.sim.world import RobotSpec, World
from convoy.transport import NetworkOptions, open_session
from convoy.types import Command
from convoy.wire import BodyPose, CameraFrame, CommandMsg, TruthBox, WireError, WorldTruth, decode, encode, keys

log = logging.getLogger("convoy.world")
SENDER = "world"


class WorldNode:
    """Runs a simulated world of ``robots`` on the network until ``stop`` is set."""

    def __init__(
        self,
        sim: SimulationSettings,
        robots: Sequence[RobotSpec],
        network: NetworkOptions,
        *,
        rate: float = 1.0,
        seed: int | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        body: NetworkOptions | None = None,
    ) -> None:
        if not rate > 0:
            raise ValueError(f"--rate must be > 0, got {rate}")
        self.sim = sim
        self.network = network
        self.body = body
        self.rate = rate
        self._clock = clock
        self._wall = wall_clock
        self.world = World(sim, robots, seed=seed)
        self.stop = threading.Event()
        self.invalid_commands = 0
        self.commands_applied = 0
        self.frames_published = 0
        self._seq: dict[str, int] = {}
        self._logged_invalid = False

    def _next(self, topic: str) -> int:
        self._seq[topic] = self._seq.get(topic, 0) + 1
        return self._seq[topic]

    def _read_commands(self, sub: Any) -> dict[str, Command]:
        fresh: dict[str, Command] = {}
        ids = set(self.world.ids)
        while (sample := sub.try_recv()) is not None:
            parsed = keys.parse_robot_topic(self.network.fleet, str(sample.key_expr))
            try:
                msg = decode(sample.payload.to_bytes(), expect=CommandMsg)
                if parsed is None or parsed[0] not in ids or msg.sender != parsed[0]:
                    raise WireError(f"command on {sample.key_expr} from {msg.sender!r} is not that robot's")
                fresh[parsed[0]] = msg.command
            except Exception as exc:  # WireError, or anything else one sample could raise: count, go on
                self.invalid_commands += 1
                if not self._logged_invalid:
                    self._logged_invalid = True
                    log.warning("dropping invalid command (%s); further ones are counted, not logged", exc)
        self.commands_applied += len(fresh)
        return fresh

    def run(self) -> int:
        import zenoh

        fleet = self.network.fleet
        robots = self.world.robots
        physics_dt = 1.0 / self.sim.physics_hz
        with (
            open_session(self.network) as session,
            contextlib.nullcontext(session) if self.body is None else open_session(self.body) as bodies,
        ):
            enc_cam = zenoh.Encoding("application/msgpack")
            cams = {
                r.id: bodies.declare_publisher(keys.robot_topic(fleet, r.id, "camera"), encoding=enc_cam)
                for r in robots
            }
            truth_pub = session.declare_publisher(keys.truth(fleet), encoding=enc_cam)
            # A ring (drop-oldest): a flood on the cmd keys can neither block Zenoh nor grow memory.
            cmd_sub = bodies.declare_subscriber(keys.all_robots(fleet, "cmd"), zenoh.handlers.RingChannel(4096))
            next_frame = {r.id: 0.0 for r in robots}
            start = self._clock()
            try:
                while not self.stop.is_set():
                    target = (self._clock() - start) * self.rate
                    if self.world.time + physics_dt > target:
                        time.sleep(min(0.002, (self.world.time + physics_dt - target) / self.rate))
                        continue
                    self.world.step(self._read_commands(cmd_sub), physics_dt)
                    boxes, observers = [], []
                    # One stamp per step: a frame and the truth rendered with it carry the same t,
                    # so the shore can match an agent's telemetry (frame_stamp) with the truth.
                    stamp = self._wall()
                    for r in robots:
                        if self.world.time + 1e-9 < next_frame[r.id]:
                            continue
                        next_frame[r.id] += 1.0 / r.camera.rate_hz
                        view = self.world.render(r.id)
                        observers.append(r.id)
                        data = view.encoded(r.camera.jpeg_quality)
                        frame = CameraFrame(
                            sender=SENDER,
                            seq=self._next(r.id),
                            t=stamp,
                            encoding="jpeg",
                            width=r.camera.width,
                            height=r.camera.height,
                            data=data,
                        )
                        cams[r.id].put(encode(frame))
                        self.frames_published += 1
                        boxes += [
                            TruthBox(r.id, target, tr.box, float(tr.visible_fraction), float(tr.range_m))
                            for target, tr in view.truth.items()
                        ]
                    if observers:
                        poses = {
                            rid: BodyPose(p.x, p.y, p.z, p.roll, p.pitch, p.yaw)
                            for rid, p in self.world.poses().items()
                        }
                        truth = WorldTruth(
                            sender=SENDER,
                            seq=self._next("truth"),
                            t=stamp,
                            poses=poses,
                            observers=tuple(observers),
                            boxes=tuple(boxes),
                        )
                        truth_pub.put(encode(truth))
            finally:
                for e in (cmd_sub, truth_pub, *cams.values()):
                    e.undeclare()
        log.info(
            "world stopped at t=%.1f s: %d frames, %d commands, %d invalid",
            self.world.time,
            self.frames_published,
            self.commands_applied,
            self.invalid_commands,
        )
        return 0
