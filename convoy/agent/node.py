"""The agent's Zenoh node: membership, the chain, state at 10 Hz, camera in, command out.

The node is a loop over events read from Zenoh channels (never work inside Zenoh callbacks):
liveliness changes re-build the roster and re-link to the robot ahead; the predecessor's state
feeds the pipeline's feed-forward; the newest camera frame goes through the pipeline (detector →
tracker → servo, :mod:`convoy.agent.core`, which knows nothing of Zenoh). Every 1/10 s the node
publishes its state and its command. Malformed messages are counted per kind, logged once per
kind, and dropped; any exception from one sample is counted the same way and the loop goes on.
The liveliness token is declared before the detector is loaded, so a robot joins the chain at once
and its perception warms up in the background. Frames are decoded and detected on a worker thread
(:mod:`convoy.agent.perception_worker`) so that state and commands keep their 10 Hz whatever a
frame costs; every queue is bounded (drop-oldest, counted). After the whole process stood still
for most of a link lease (SIGSTOP, a paused VM) the node closes and re-opens its sessions
(:mod:`convoy.agent.stall` says why), so that every peer hears it afresh.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from convoy import types
from convoy.agent.core import AgentCore, StepResult
from convoy.agent.perception_worker import PerceptionWorker
from convoy.agent.stall import StallWatch
from convoy.config import RobotConfig
from convoy.control.servo import AheadState
from convoy.membership import Member, Roster
from convoy.summary import summarize
from convoy.transport import NetworkOptions, open_session
from convoy.transport.history import DEFAULT_HISTORY_S, cache_samples, cached_publisher
from convoy.transport.inbox import Inbox, PayloadInbox
from convoy.wire import CameraFrame, CommandMsg, State, Telemetry, WireError, decode, encode, keys

log = logging.getLogger("convoy.agent")

STATE_PERIOD_S = 0.1
ALIVE_QUEUE = 4096  # liveliness events waiting to be read (drop-oldest beyond: a token flood)
AHEAD_QUEUE = 1024  # states of the robot ahead waiting to be read (10 Hz normally: 100 s of them)
TICK_WAIT_S = 0.02  # longest the 10 Hz tick waits for the perception step in progress
STALL_FRACTION = 0.75
"""A process that stood still this fraction of the link lease re-opens its sessions
(:mod:`convoy.agent.stall`): Zenoh's keep-alives go every quarter lease, so after a freeze this long its
peers may have closed their links to it."""


@dataclass
class Counters:
    """Messages received and rejected, per kind; each rejected kind is logged once."""

    received: dict[str, int] = field(default_factory=dict)
    invalid: dict[str, int] = field(default_factory=dict)
    _logged: set[str] = field(default_factory=set)

    def ok(self, kind: str) -> None:
        self.received[kind] = self.received.get(kind, 0) + 1

    def bad(self, kind: str, exc: Exception) -> None:
        self.invalid[kind] = self.invalid.get(kind, 0) + 1
        if kind not in self._logged:
            self._logged.add(kind)
            log.warning("dropping invalid %s message (%s); further ones are counted, not logged", kind, exc)

    @property
    def invalid_total(self) -> int:
        return sum(self.invalid.values())


class AgentNode:
    """One robot's agent on the network. ``run()`` returns when ``stop`` is set.

    ``pipeline_factory`` builds the perception-and-control pipeline (it may take seconds: model
    loading); it runs in a background thread after the node has joined the fleet. ``None`` runs the
    node with membership and state only (every command zero).

    Two links, as on a real robot: the *fleet* session (``network``) carries liveliness, state and
    telemetry; the *body* (``body``, see :func:`convoy.transport.body_network`) carries the camera
    frames in and the commands out, to the robot's own hardware driver or the simulated world. Cutting
    the fleet link leaves the robot its eyes and thrusters. Without ``body`` both ride on the fleet
    session. ``camera`` (a :class:`convoy.agent.camera.LocalCamera`) replaces the camera key; it is
    started once the pipeline is ready, so a recorded video is seen from its first frame.
    State and telemetry are published with a cache of ``history_s`` seconds
    (:mod:`convoy.transport.history`): a shore recovers what an outage that long made it miss.
    ``telemetry_hz`` (0: every step) caps the telemetry rate for a link too slow to carry one
    message per camera frame (an acoustic modem): the state still goes at 10 Hz.
    """

    def __init__(
        self,
        robot: RobotConfig,
        network: NetworkOptions,
        pipeline_factory: Callable[[], AgentCore] | None = None,
        *,
        wall_clock: Callable[[], float] = time.time,
        mono_clock: Callable[[], float] = time.monotonic,
        camera: Any = None,
        body: NetworkOptions | None = None,
        history_s: float = DEFAULT_HISTORY_S,
        telemetry_hz: float = 0.0,
    ) -> None:
        self.robot = robot
        self.network = network
        self.body = body  # the body link's session (camera in, command out); None: both ride on the fleet session
        self.history_s = history_s
        self.telemetry_hz = telemetry_hz  # 0: telemetry for every step; else at most this often (a slow link)
        self._last_telemetry: float | None = None
        self.fleet = network.fleet
        self._factory = pipeline_factory
        self._camera = camera  # a LocalCamera (video file or device) instead of the camera key
        self._pipeline: AgentCore | None = None
        self._pipeline_error: str | None = None
        self._loader: threading.Thread | None = None
        self._wall = wall_clock
        self._mono = mono_clock
        self.stop = threading.Event()
        self.wake = threading.Event()  # set by every arriving sample; set it after ``stop`` to end the loop at once
        self.roster = Roster(network.debounce_s)
        self.predecessor: Member | None = None
        self.counters = Counters()
        self.ahead: AheadState | None = None
        self.command = types.Command.zero()
        self._seq: dict[str, int] = {}
        self.relinks = 0
        self.reopens = 0  # sessions re-opened after the process stood still (see STALL_FRACTION)
        self.links = 0
        self.target_visible = False
        self.queue_dropped = 0
        self._pipe_lock = threading.Lock()  # the pipeline is stepped by the worker and ticked by the loop

    @property
    def pipeline(self) -> AgentCore | None:
        """The agent core once it has been built (None while its model loads, or if it failed)."""
        return self._pipeline

    # ----------------------------------------------------------------- decisions (pure)
    @property
    def mode(self) -> str:
        """The pipeline's mode (:data:`convoy.vocab.MODES`); without a pipeline (perception off or still
        loading) the one that membership alone gives: leading, stopped or orphaned."""
        if self._pipeline is not None:
            return self._pipeline.mode
        if self.predecessor is None:
            return "leading" if self.robot.role == "leader" else "orphaned"
        return "stopped"

    def _next_seq(self, topic: str) -> int:
        """Sequence numbers count per topic, so a receiver can tell lost messages from interleaving."""
        self._seq[topic] = self._seq.get(topic, 0) + 1
        return self._seq[topic]

    def state_message(self) -> State:
        return State(
            sender=self.robot.id,
            seq=self._next_seq("state"),
            t=self._wall(),
            rank=self.robot.rank,
            role=self.robot.role,
            mode=self.mode,
            predecessor=self.predecessor.robot if self.predecessor else None,
            command=self.command,
            target_visible=self.target_visible,
            invalid_rx=self.counters.invalid_total,
            health={
                "relinks": float(self.relinks),
                "reopens": float(self.reopens),
                "links": float(self.links),
                "perception_ready": float(self._pipeline is not None),
                "perception_failed": float(self._pipeline_error is not None),
                "queue_dropped": float(self.queue_dropped),
            },
        )

    # ----------------------------------------------------------------- the loop
    def _load_pipeline(self) -> None:
        try:
            self._pipeline = self._factory() if self._factory else None
        except Exception as exc:  # a broken model must not take membership down with it
            self._pipeline_error = f"{type(exc).__name__}: {exc}"
            log.error("%s: perception failed to start: %s", self.robot.id, self._pipeline_error)

    def _open_body(self, fleet_session: Any) -> Any:
        """The body link's session (a context manager): its own session, or the fleet's own."""
        return contextlib.nullcontext(fleet_session) if self.body is None else open_session(self.body)

    def run(self) -> int:
        """Run until ``stop`` is set. After the process stood still for most of a link lease (SIGSTOP, a
        paused VM) the node closes and re-opens its sessions, so that every peer hears it afresh."""
        limit = STALL_FRACTION * self.network.lease_ms / 1000.0
        watch = StallWatch(self._mono, limit, on_stall=self.wake.set, name=f"{self.robot.id}-stall").start()
        try:
            while (stall := self._run_sessions(watch)) is not None:
                self._after_stall(stall)
        finally:
            watch.close()
        return 0

    def _after_stall(self, stall: float) -> None:
        self.reopens += 1
        log.warning(
            "%s: the process stood still %.2f s (link lease %.2f s): re-opening the sessions",
            self.robot.id,
            stall,
            self.network.lease_ms / 1000.0,
        )
        # A fresh view: the new liveliness subscriber hears who is alive now, and the robot ahead is
        # subscribed to again on the new session.
        self.roster = Roster(self.network.debounce_s)
        self.predecessor = None
        self.ahead = None

    def _run_sessions(self, watch: StallWatch) -> float | None:
        """One life of the fleet and body sessions; None when ``stop`` ends it, else the stall (s) that did."""
        import zenoh

        fleet, me = self.fleet, self.robot.id
        with open_session(self.network) as session, self._open_body(session) as body:
            token = session.liveliness().declare_token(keys.alive(fleet, self.robot.rank, me))
            wake = self.wake
            alive_in = Inbox(wake, maxlen=ALIVE_QUEUE)
            alive_sub = session.liveliness().declare_subscriber(keys.alive_all(fleet), alive_in, history=True)
            enc = zenoh.Encoding("application/msgpack")
            state_pub = cached_publisher(
                session,
                keys.robot_topic(fleet, me, "state"),
                cache_samples(self.history_s, 1.0 / STATE_PERIOD_S),
                encoding=enc,
            )
            tele_pub = cached_publisher(
                session,
                keys.robot_topic(fleet, me, "telemetry"),
                cache_samples(self.history_s, self.telemetry_hz or self.robot.camera.rate_hz),
                encoding=enc,
            )
            cmd_pub = body.declare_publisher(
                keys.robot_topic(fleet, me, "cmd"), encoding=enc, priority=zenoh.Priority.INTERACTIVE_HIGH
            )
            camera_in = Inbox(wake, maxlen=2)  # the newest frames only: act on what is seen now
            camera_sub = body.declare_subscriber(keys.robot_topic(fleet, me, "camera"), camera_in)
            pred_sub = pred_in = None
            if self._camera is not None:
                self._camera.notify = wake.set
            if self._factory is not None and self._loader is None:  # once, after this robot has joined
                self._loader = threading.Thread(target=self._load_pipeline, name=f"{me}-perception", daemon=True)
                self._loader.start()
            worker = PerceptionWorker(f"{me}-frames", self._perceive, lambda exc: self.counters.bad("camera", exc))
            next_state = next_links = self._mono()
            try:
                while not self.stop.is_set():
                    # Sleep until a sample arrives, the next 10 Hz tick is due or a departed robot's debounce ends.
                    due = min(next_state, next_links, self.roster.next_expiry() or next_state)
                    wake.wait(max(0.0, due - self._mono()))
                    wake.clear()
                    now = self._mono()
                    if (stall := watch.take()) is not None:  # also a freeze while these sessions opened
                        return stall
                    if self._drain_liveliness(alive_in) | self.roster.expire(now):
                        pred_sub, pred_in = self._relink(session, pred_sub, pred_in)
                    if pred_in is not None:
                        self._drain_ahead(pred_in)
                    pipe = self._pipeline
                    if self._camera is not None:
                        self._start_camera()
                        local = self._camera.latest()
                        if local is not None and pipe is not None:
                            worker.submit((lambda p, t, local=local: self._local_step(p, local, t), tele_pub))
                    frame = camera_in.try_recv()
                    if frame is not None and len(camera_in):
                        wake.set()  # another frame is waiting: come straight back for it
                    if frame is not None:
                        self._on_frame(worker if pipe is not None else None, frame, tele_pub)
                    self.queue_dropped = alive_in.dropped + (pred_in.dropped if pred_in is not None else 0)
                    if now >= next_links:
                        # Direct Zenoh links of this session (the mesh shape's neighbours), once a second.
                        self.links = len(list(session.info.peers_zid())) + len(list(session.info.routers_zid()))
                        next_links = now + 1.0
                    if now >= next_state:
                        if pipe is not None:
                            self._tick(pipe, now)
                        cmd_pub.put(
                            encode(
                                CommandMsg(
                                    sender=me,
                                    seq=self._next_seq("cmd"),
                                    t=self._wall(),
                                    command=self.command,
                                    mode=self.mode,
                                )
                            )
                        )
                        state_pub.put(encode(self.state_message()))
                        # Skip missed ticks rather than bursting to catch up after a stall.
                        next_state = max(next_state + STATE_PERIOD_S, now)
            finally:
                token.undeclare()  # first: the fleet must learn at once that this robot is going
                worker.close()
                for entity in (pred_sub, camera_sub, tele_pub, cmd_pub, state_pub, alive_sub):
                    if entity is not None:
                        entity.undeclare()
        return None

    def _start_camera(self) -> None:
        """Start the local camera once there is a pipeline to see its frames (or none will come)."""
        if not self._camera.started and (
            self._pipeline is not None or self._factory is None or self._pipeline_error is not None
        ):
            self._camera.start()

    def _tick(self, pipe: AgentCore, now: float) -> None:
        """The 10 Hz command; if a perception step holds the pipeline longer than ``TICK_WAIT_S``, the
        last command stands rather than delaying state and command."""
        if not self._pipe_lock.acquire(timeout=TICK_WAIT_S):
            return
        try:
            pipe.set_context(self.predecessor is not None, self.ahead)
            self.command = pipe.tick(now)
        finally:
            self._pipe_lock.release()

    def _perceive(self, job: tuple[Callable[[AgentCore, float], Any], Any]) -> None:
        """Worker thread: run one perception step under the pipeline lock, then publish its telemetry."""
        step, tele_pub = job
        pipe = self._pipeline
        if pipe is None:
            return
        with self._pipe_lock:
            pipe.set_context(self.predecessor is not None, self.ahead)
            out = step(pipe, self._mono())
        if out is not None:
            self._publish_step(pipe, out[0], out[1], tele_pub)

    def _drain_liveliness(self, sub: Any) -> bool:
        import zenoh

        changed = False
        while (sample := sub.try_recv()) is not None:
            try:
                key = str(sample.key_expr)
                parsed = keys.parse_alive(self.fleet, key)
                if parsed is None:
                    continue
                rank, robot = parsed
                if sample.kind == zenoh.SampleKind.PUT:
                    changed |= self.roster.join(rank, robot, key, self._mono())
                else:
                    changed |= self.roster.leave(rank, robot, key, self._mono())
            except Exception as exc:  # one odd sample must not stop the loop
                self.counters.bad("alive", exc)
        return changed

    def _relink(self, session: Any, pred_sub: Any, pred_in: PayloadInbox | None) -> tuple[Any, PayloadInbox | None]:
        new = self.roster.predecessor(self.robot.rank, self.robot.id)
        if new == self.predecessor:
            return pred_sub, pred_in
        log.info(
            "%s: now following %s (was %s)",
            self.robot.id,
            new.robot if new else None,
            self.predecessor.robot if self.predecessor else None,
        )
        self.relinks += 1
        self.predecessor = new
        self.ahead = None
        if pred_sub is not None:
            pred_sub.undeclare()
        if new is None:
            return None, None
        # A bounded queue: every message is looked at (so every malformed one is counted) unless a
        # flood outruns the loop, when the oldest are dropped and counted. Payloads are copied on
        # arrival so queued samples never pin Zenoh's receive buffers.
        inbox = PayloadInbox(AHEAD_QUEUE, self.wake)
        return session.declare_subscriber(keys.robot_topic(self.fleet, new.robot, "state"), inbox), inbox

    def _drain_ahead(self, sub: Any) -> None:
        while (item := sub.try_recv()) is not None:
            try:
                self._on_ahead(item[0], item[1])
            except Exception as exc:  # WireError, or anything else one sample could raise
                self.counters.bad("state", exc)

    def _on_ahead(self, key: str, data: bytes) -> None:
        msg = decode(data, expect=State)
        # A state speaks for the robot of its key (the one key a secured fleet lets it put on), and
        # only the robot ahead's counts: anything else is dropped and counted.
        parsed = keys.parse_robot_topic(self.fleet, key)
        if parsed is None or parsed[1] != "state" or msg.sender != parsed[0]:
            raise WireError(f"state on {summarize(key)} claims sender {msg.sender!r}")
        if self.predecessor is None or msg.sender != self.predecessor.robot:
            raise WireError(f"sender {msg.sender!r} is not the robot ahead")
        self.counters.ok("state")
        # Stamp it on this node's monotonic clock (the message carries the sender's wall clock).
        stamp = self._mono() - max(0.0, self._wall() - msg.t)
        c = msg.command
        self.ahead = AheadState(forward=c.forward, yaw_rate=c.yaw_rate, vertical=c.vertical, stamp=stamp)

    def _local_step(self, pipe: AgentCore, local: tuple[Any, float], now: float) -> tuple[Any, float] | None:
        """Worker thread: one step on a frame of the local camera; (result, frame stamp on the wall clock)."""
        image, stamp = local
        try:
            frame = types.Frame(image, stamp)
        except ValueError as exc:
            self.counters.bad("camera", exc)
            return None
        # The frame's time on the wall clock: its monotonic stamp plus the clocks' offset, both read
        # together (reading the wall clock after the step would add the step's duration).
        return pipe.step(frame, now), stamp + (self._wall() - self._mono())

    def _on_frame(self, worker: PerceptionWorker | None, sample: Any, tele_pub: Any) -> None:
        """Loop: validate a camera sample (cheap) and hand it to the perception worker (None: no pipeline yet)."""
        try:
            msg = decode(sample.payload.to_bytes(), expect=CameraFrame)
        except Exception as exc:  # WireError, or anything else one sample could raise
            self.counters.bad("camera", exc)
            return
        self.counters.ok("camera")
        if worker is not None:
            worker.submit((lambda p, t: self._encoded_step(p, msg, t), tele_pub))

    def _encoded_step(self, pipe: AgentCore, msg: CameraFrame, now: float) -> tuple[Any, float]:
        """Worker thread: decode and step one camera frame (its header is checked before decoding)."""
        # The frame's stamp is the sender's wall clock; the pipeline runs on this node's monotonic
        # clock, so carry the frame's age over rather than mixing clocks.
        stamp = now - max(0.0, self._wall() - msg.t)
        return pipe.step_encoded(msg.data, stamp, now), msg.t

    def _publish_step(self, pipe: AgentCore, result: StepResult, frame_stamp: float, tele_pub: Any) -> None:
        """Take a pipeline step's command and publish its telemetry (``frame_stamp``: wall clock), at most
        ``telemetry_hz`` times a second when that is set."""
        self.command = result.command
        self.target_visible = result.track is not None
        if self.telemetry_hz > 0:
            now = self._mono()
            if self._last_telemetry is not None and now - self._last_telemetry < 1.0 / self.telemetry_hz:
                return
            self._last_telemetry = now
        msg = telemetry_message(
            self.robot.id, self._next_seq("telemetry"), self._wall(), frame_stamp, result, pipe.counters
        )
        tele_pub.put(encode(msg))


def telemetry_message(
    robot: str, seq: int, t: float, frame_stamp: float, result: StepResult, counters: dict[str, int]
) -> Telemetry:
    """The wire form of one pipeline step: the one conversion from :class:`StepResult` to the wire."""
    counters = {k: v for k, v in counters.items() if v}
    return Telemetry(
        sender=robot,
        seq=seq,
        t=t,
        mode=result.mode,
        frame_stamp=frame_stamp,
        detection=result.detection,
        track=result.track,
        errors=result.errors,
        command=result.command,
        timings_ms=dict(list(result.timings_ms.items())[:16]),
        counters={k: int(v) for k, v in list(counters.items())[:16]},
    )
