"""The agent's pure core: camera frame → detector → tracker → servo → command, with no I/O.

:class:`AgentCore` knows nothing of Zenoh or of wall-clock time: the caller passes every frame with
its timestamp and the current time, so the same core runs in the multi-process convoy
(``convoy.agent.node``), in the single-process lockstep simulation (``convoy.agent.lockstep``) and
over a recorded video. Per call it returns a :class:`StepResult`: the command, the mode, the
detection, the track, the servo errors and the time each stage took, as typed values
(:func:`convoy.agent.node.telemetry_message` is the one conversion to the wire).

Membership tells roles; the camera tells whom to follow. A robot with role ``leader`` that
membership puts at the head (no robot ahead in the roster) runs the mission; every other robot
follows what its camera sees, whether or not membership names a robot ahead, as the paper's robots
did with no network at all. Losing the robot ahead from the roster (or the whole link) changes only
the mode reported: the tracker and the servo go on, and the robot stops only when vision has lost
the robot for ``servo.stop_after_s``.

Modes (DESIGN §5, :data:`convoy.vocab.MODES`): ``leading`` (leader role at the head of the roster:
the mission's command); ``following`` (a box drives the servo, and membership names the robot
ahead); ``following-by-sight`` (a box drives the servo, and membership names no robot ahead: the
link is down, or the robot runs alone on a video); ``searching`` (the servo's bounded search after
a loss); ``stopped`` (no box for ``servo.stop_after_s``: every command zero, as in the paper) and
``orphaned`` (the same with no robot ahead in the roster either: nothing to follow).

Bad input never stops the core or produces a bad command: a JPEG that does not decode, a frame of
the wrong size, a frame older than the last one, a detector that raises or returns non-finite
boxes are counted in :attr:`AgentCore.counters` and treated as a frame without detections, so the
tracker coasts and the servo holds on the prediction, then stops.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from convoy.control.servo import AheadState, ServoOutput, VisualServo
from convoy.perception.tracker import BoxTracker
from convoy.types import Command, Detection, Frame, ServoErrors, Track
from convoy.wire.images import image_size

__all__ = ["AgentCore", "AheadState", "StepResult", "COUNTERS"]

COUNTERS = ("frames", "ticks", "corrupt_frame", "wrong_size", "out_of_order", "detector_error", "detector_invalid")
"""The names in :attr:`AgentCore.counters`."""

UNLINKED_MODES = {"following": "following-by-sight", "stopped": "orphaned"}
"""The servo's mode → the mode reported when membership names no robot ahead (searching stays searching)."""


@dataclass(frozen=True, slots=True)
class StepResult:
    """What one step decided and why.

    ``detection`` is the most confident valid detection of the frame (of ``detections``), ``track``
    the tracker's belief at the time of the command, ``errors`` the servo's errors for it, ``stamp``
    the frame's time (None for a tick without a frame), ``timings_ms`` each stage's duration and
    ``issue`` the counter name of bad input, if any.
    """

    command: Command
    mode: str
    detection: Detection | None = None
    detections: int = 0
    track: Track | None = None
    errors: ServoErrors = ServoErrors()
    saturated: tuple[bool, bool, bool] = (False, False, False)
    stamp: float | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)
    issue: str | None = None


def _valid_detection(d: Any) -> bool:
    if not isinstance(d, Detection):
        return False
    vals = (d.box.cx, d.box.cy, d.box.w, d.box.h, d.confidence)
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals) and 0 <= d.confidence <= 1


class AgentCore:
    """One robot's pipeline (see the module docstring); :func:`convoy.agent.build.build_core` makes one.

    ``robot_config`` is a :class:`convoy.config.RobotConfig` (or anything with ``id``, ``role`` and
    ``camera``). ``detector`` has ``detect(image, t) -> list[Detection]`` (None for a leader that never
    follows); ``mission`` has ``command(t) -> Command`` with ``t`` seconds since the core's first call
    (the leader's script). ``clock`` measures stage durations for telemetry only.
    """

    def __init__(
        self,
        robot_config: Any,
        detector: Any | None,
        tracker: BoxTracker,
        servo: VisualServo,
        mission: Any | None = None,
        *,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.config = robot_config
        cam = robot_config.camera
        self.detector = detector
        self.tracker = tracker
        self.servo = servo
        self.mission = mission
        self.clock = clock
        self.counters: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self.frame_size = (int(cam.width), int(cam.height))
        self.role = robot_config.role
        self._has_predecessor = self.role != "leader"
        self._ahead: AheadState | None = None
        self._last_stamp: float | None = None
        self._mission_t0: float | None = None
        self.last_command = Command.zero()
        self.mode = "leading" if self.role == "leader" else "stopped"  # until the first step

    # -- context ---------------------------------------------------------------------------------
    def set_context(self, has_predecessor: bool, ahead_state: AheadState | None = None) -> None:
        """Whether membership names a robot ahead, and its latest reported state (for feed-forward).

        It decides only who leads (a leader with none runs the mission) and the mode reported; a
        follower's tracker and servo are never reset by it: the camera says whom to follow.
        """
        self._has_predecessor = bool(has_predecessor)
        self._ahead = ahead_state

    # -- steps -----------------------------------------------------------------------------------
    def step_encoded(self, data: bytes, stamp: float, now: float) -> StepResult:
        """Decode an encoded frame (JPEG or PNG) with OpenCV and :meth:`step` it.

        The size its header declares is checked against the camera first: a frame of any other size
        (an image bomb of 10000×10000 included) is never decoded."""
        import cv2

        size = image_size(data)
        if size != self.frame_size:
            issue = "corrupt_frame" if size is None else "wrong_size"
            self.counters[issue] += 1
            return self._no_frame(now, issue, {"decode": 0.0})
        t0 = self.clock()
        try:
            buf = np.frombuffer(data, dtype=np.uint8)
            image = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
        except (cv2.error, TypeError, ValueError):
            image = None
        decode_ms = (self.clock() - t0) * 1e3
        if image is None or image.ndim != 3 or image.shape[2] != 3 or not math.isfinite(stamp):
            self.counters["corrupt_frame"] += 1
            return self._no_frame(now, "corrupt_frame", {"decode": decode_ms})
        return self._step_image(image, float(stamp), now, {"decode": decode_ms})

    def step(self, frame: Frame, now: float) -> StepResult:
        """Process one decoded frame taken at ``frame.stamp``; the command at ``now``."""
        return self._step_image(frame.image, frame.stamp, now, {"decode": 0.0})

    def tick(self, now: float) -> Command:
        """The command at ``now`` when no frame arrived (the 10 Hz command): the tracker's prediction."""
        self.counters["ticks"] += 1
        return self._no_frame(now, None, {}).command

    # -- internals -------------------------------------------------------------------------------
    def _check_now(self, now: float) -> None:
        if not math.isfinite(now):
            raise ValueError(f"agent time must be finite, got {now!r}")

    def _special_mode(self, now: float) -> StepResult | None:
        """Leading (a leader at the head of the roster): the command comes from the mission, not vision."""
        if self._has_predecessor or self.role != "leader":
            return None
        if self._mission_t0 is None:
            self._mission_t0 = now
        cmd = self.mission.command(now - self._mission_t0) if self.mission is not None else Command.zero()
        if not isinstance(cmd, Command):
            cmd = Command.zero()
        return self._result(StepResult(cmd, "leading"))

    def _step_image(self, image: np.ndarray, stamp: float, now: float, timings: dict[str, float]) -> StepResult:
        self._check_now(now)
        self.counters["frames"] += 1
        special = self._special_mode(now)
        if special is not None:
            return special
        w, h = self.frame_size
        if not isinstance(image, np.ndarray) or image.shape[:2] != (h, w) or image.dtype != np.uint8:
            self.counters["wrong_size"] += 1
            return self._no_frame(now, "wrong_size", timings)
        if self._last_stamp is not None and stamp < self._last_stamp:
            self.counters["out_of_order"] += 1
            return self._no_frame(now, "out_of_order", timings)
        self._last_stamp = stamp

        t0 = self.clock()
        dets: list[Detection] = []
        issue = None
        if self.detector is not None:
            try:
                raw = self.detector.detect(image, stamp)
                dets = [d for d in raw if _valid_detection(d)]
                if len(dets) != len(raw):
                    self.counters["detector_invalid"] += 1
                    issue = "detector_invalid"
            except Exception as exc:  # a failing detector must not stop the robot's loop
                self.counters["detector_error"] += 1
                issue = f"detector_error: {type(exc).__name__}"
                dets = []
        t1 = self.clock()
        rates = (self.last_command.yaw_rate, self.last_command.pitch_rate)
        track = self.tracker.update(dets, stamp, own_rates=rates)
        if track is not None and now > stamp:
            track = self.tracker.predict(now)  # the box at the time of the command (latency)
        t2 = self.clock()
        out = self.servo.command(track, now, self._ahead)
        t3 = self.clock()
        timings = dict(timings, detect=(t1 - t0) * 1e3, track=(t2 - t1) * 1e3, servo=(t3 - t2) * 1e3)
        best = max(dets, key=lambda d: d.confidence) if dets else None
        return self._servo_result(out, track, best, len(dets), timings, issue, stamp)

    def _no_frame(self, now: float, issue: str | None, timings: dict[str, float]) -> StepResult:
        self._check_now(now)
        special = self._special_mode(now)
        if special is not None:
            return special
        t0 = self.clock()
        track = self.tracker.predict(now)
        t1 = self.clock()
        out = self.servo.command(track, now, self._ahead)
        t2 = self.clock()
        timings = dict(timings, track=(t1 - t0) * 1e3, servo=(t2 - t1) * 1e3)
        return self._servo_result(out, track, None, 0, timings, issue, None)

    def _servo_result(
        self,
        out: ServoOutput,
        track: Track | None,
        best: Detection | None,
        n: int,
        timings: dict[str, float],
        issue: str | None,
        stamp: float | None,
    ) -> StepResult:
        timings_ms = {k: round(float(v), 4) for k, v in timings.items()}
        mode = out.mode if self._has_predecessor else UNLINKED_MODES.get(out.mode, out.mode)
        return self._result(
            StepResult(out.command, mode, best, n, track, out.errors, out.saturated, stamp, timings_ms, issue)
        )

    def _result(self, result: StepResult) -> StepResult:
        self.last_command = result.command
        self.mode = result.mode
        return result
