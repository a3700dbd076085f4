"""Per-follower statistics of a convoy run, as the paper measures them (used by ``convoy sim``).

A *track* is the paper's (§VI): a run of true-positive frames with at most ``max_interrupt_s``
(3 s) of interruption. :class:`FollowerStats` accumulates, per camera frame, whether the robot
ahead was in view (ground truth), whether the agent's box was a true positive (IoU ≥ 0.5 with the
true box), the distance to the robot ahead and the servo's area error; :meth:`FollowerStats.summary`
gives the figures ``convoy sim`` prints. Pure: times are passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class FollowerStats:
    """Accumulates one follower's frames (call :meth:`add` in time order)."""

    id: str
    max_interrupt_s: float = 3.0
    iou_threshold: float = 0.5
    _frames: int = 0
    _in_view: int = 0
    _last_t: float | None = None
    _last_in_view_t: float | None = None
    _max_gap_s: float = 0.0
    _first_t: float | None = None
    _tracks: list[tuple[float, float]] = field(default_factory=list)  # (start, last true positive)
    _distances: list[float] = field(default_factory=list)
    _area_sq: float = 0.0
    _area_n: int = 0

    def add(self, t: float, in_view: bool, iou: float | None, distance_m: float, area_error: float | None) -> None:
        """One frame at ``t``: truth visibility, IoU of the agent's box (None: no box), range, area error."""
        if self._last_t is not None and t < self._last_t:
            raise ValueError(f"frames must come in time order: got t={t} after t={self._last_t}")
        if self._first_t is None:
            self._first_t = t
            self._last_in_view_t = t
        self._last_t = t
        self._frames += 1
        if in_view:
            self._in_view += 1
            self._last_in_view_t = t
        elif self._last_in_view_t is not None:
            self._max_gap_s = max(self._max_gap_s, t - self._last_in_view_t)
        if in_view and iou is not None and iou >= self.iou_threshold:
            if self._tracks and t - self._tracks[-1][1] <= self.max_interrupt_s:
                self._tracks[-1] = (self._tracks[-1][0], t)
            else:
                self._tracks.append((t, t))
        if math.isfinite(distance_m):
            self._distances.append(distance_m)
        if area_error is not None and math.isfinite(area_error):
            self._area_sq += area_error * area_error
            self._area_n += 1

    def track_lengths(self) -> list[float]:
        """Durations (s) of the paper's tracks so far."""
        return [b - a for a, b in self._tracks]

    def summary(self) -> dict:
        """``{"id", "in_view", "max_gap_s", "mean_track_s", "tracks", "mean_distance_m", "area_error_rms"}``."""
        lengths = self.track_lengths()
        return {
            "id": self.id,
            "in_view": round(self._in_view / self._frames, 4) if self._frames else 0.0,
            "max_gap_s": round(self._max_gap_s, 3),
            "mean_track_s": round(sum(lengths) / len(lengths), 3) if lengths else 0.0,
            "tracks": len(lengths),
            "longest_track_s": round(max(lengths), 3) if lengths else 0.0,
            "mean_distance_m": round(sum(self._distances) / len(self._distances), 3) if self._distances else None,
            "area_error_rms": round(math.sqrt(self._area_sq / self._area_n), 4) if self._area_n else None,
        }


# --------------------------------------------------------------------------------------------------
# The lockstep convoy: the same agent cores as the networked convoy, one process, no Zenoh.


class OracleDetector:
    """Development aid only: the true box of the robot ahead, with noise and random misses.

    Lets the control loop be studied apart from the learned detector (``convoy sim --detector
    oracle``). It reads :attr:`truth`, which the lockstep loop sets before each frame; a real
    agent never has this. ``miss_rate`` drops detections at random, ``noise`` jitters the box by that
    fraction of its size.
    """

    name = "oracle"

    def __init__(self, seed: int, miss_rate: float = 0.1, noise: float = 0.03) -> None:
        import numpy as np

        self.truth = None
        self.miss_rate = miss_rate
        self.noise = noise
        self._rng = np.random.default_rng(seed)

    def detect(self, image, t: float) -> list:
        from convoy.types import Box, Detection

        tr = self.truth
        if tr is None or self._rng.random() < self.miss_rate:
            return []
        b = tr.box
        n = self._rng.normal(0.0, self.noise, 4)
        box = Box(b.cx + n[0] * b.w, b.cy + n[1] * b.h, max(1e-3, b.w * (1 + n[2])), max(1e-3, b.h * (1 + n[3])))
        return [Detection(box, float(min(1.0, max(0.0, 0.9 * tr.visible_fraction + 0.1))))]


def run_lockstep(topology, duration_s: float, *, detector: str | None = None, seed: int | None = None,
                 feed_forward: bool | None = None, progress=None) -> dict:
    """Run a simulated convoy in lockstep for ``duration_s`` simulated seconds; return the summary.

    Every robot gets an :class:`~convoy.agent.core.AgentCore` built from its config exactly as
    ``convoy agent`` builds it (detector by name, tracker, servo, the leader's mission); the world
    renders each follower's camera at its frame rate, the core steps on the JPEG bytes, and the
    commands go back into the world. Deterministic for a given seed. ``detector`` overrides every
    follower's detector name (``"oracle"``: :class:`OracleDetector`). ``progress(t)`` is called
    once per simulated second.
    """
    import dataclasses

    from convoy.agent.core import AgentCore
    from convoy.control.servo import AheadState, VisualServo
    from convoy.perception.detector import create
    from convoy.perception.tracker import create_tracker, focal_from_fov
    from convoy.settings import ConfigError
    from convoy.sim.mission import Mission
    from convoy.sim.world import RobotSpec, World
    from convoy.types import Box

    sim = topology.simulation
    if sim is None:
        raise ConfigError(f"{topology.source}: has no [simulation] section")
    seed = sim.seed if seed is None else seed
    robots = topology.robots
    world = World(sim, [RobotSpec(r.id, r.rank, r.role, r.body, r.camera) for r in robots], seed=seed)
    cores, oracles, stats = {}, {}, {}
    for i, (r, path) in enumerate(zip(robots, topology.robot_files)):
        if feed_forward is not None:
            ff = dataclasses.replace(r.servo.feedforward, enabled=feed_forward)
            r = dataclasses.replace(r, servo=dataclasses.replace(r.servo, feedforward=ff))
        det = None
        mission = None
        if i == 0:
            mission = Mission(sim.mission, seed=seed)
        elif detector == "oracle":
            det = oracles[r.id] = OracleDetector(seed * 1000 + i)
        else:
            settings = r.detector if detector is None else dataclasses.replace(r.detector, name=detector)
            det = create(settings, path.parent)
        focal = focal_from_fov(r.camera.hfov_deg, r.camera.width / r.camera.height)
        cores[r.id] = AgentCore(r, det, create_tracker(r.tracker, focal=focal), VisualServo(r.servo), mission=mission)
        cores[r.id].set_context(i > 0)
        if i > 0:
            stats[r.id] = FollowerStats(r.id)
    period = 1.0 / robots[0].camera.rate_hz
    steps = int(round(duration_s / period))
    commands = {}
    next_progress = 1.0
    for k in range(steps):
        t = k * period
        for i, r in enumerate(robots):
            core = cores[r.id]
            if i == 0:
                commands[r.id] = core.tick(t)
                continue
            ahead = robots[i - 1]
            c = commands.get(ahead.id)
            if c is not None:
                core.set_context(True, AheadState(forward=c.forward, yaw_rate=c.yaw_rate, vertical=c.vertical, stamp=t))
            view = world.render(r.id)
            truth = view.ahead(ahead.id)
            if r.id in oracles:
                oracles[r.id].truth = truth
            data = view.jpeg if view.jpeg is not None else _jpeg(view.image, r.camera.jpeg_quality)
            result = core.step_encoded(data, t, t)
            commands[r.id] = result.command
            trk = result.telemetry.get("track")
            iou = None
            if trk is not None and truth is not None:
                iou = Box(*trk["box"]).iou(truth.box)
            a, b = world.pose(r.id), world.pose(ahead.id)
            dist = math.dist((a.x, a.y, a.z), (b.x, b.y, b.z))
            errs = result.telemetry.get("errors")
            stats[r.id].add(t, truth is not None, iou, dist, errs[2] if errs and trk is not None else None)
        world.step(commands, period)
        if progress is not None and t >= next_progress:
            progress(t)
            next_progress += 1.0
    return {
        "topology": topology.name,
        "duration_s": round(steps * period, 3),
        "seed": seed,
        "detector": detector or robots[-1].detector.name,
        "followers": [s.summary() for s in stats.values()],
    }


def _jpeg(image, quality: int) -> bytes:
    from convoy.sim.world import encode_jpeg

    return encode_jpeg(image, quality)
