"""The agent core: modes, the pipeline, and bad input that must never make a bad command."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest

from convoy.agent.build import build_core
from convoy.agent.core import AgentCore, AheadState
from convoy.config import RobotConfig
from convoy.types import Box, Command, Detection, Frame


class ScriptedDetector:
    """Returns a box at a fixed place (or whatever ``fn(t)`` gives) for every image."""

    def __init__(self, fn=None) -> None:
        self.fn = fn or (lambda t: [Detection(Box(0.7, 0.5, 0.2, 0.1), 0.9)])
        self.calls = 0

    def detect(self, image: np.ndarray, t: float) -> list[Detection]:
        self.calls += 1
        return self.fn(t)


class RaisingDetector:
    def detect(self, image: np.ndarray, t: float) -> list[Detection]:
        raise RuntimeError("onnxruntime failed")


def nan_detection() -> Detection:
    """A Detection whose box holds NaN, made the way a buggy detector could (bypassing validation)."""
    box = object.__new__(Box)
    for k, v in zip(("cx", "cy", "w", "h"), (float("nan"), 0.5, 0.2, 0.1)):
        object.__setattr__(box, k, v)
    d = object.__new__(Detection)
    object.__setattr__(d, "box", box)
    object.__setattr__(d, "confidence", 0.9)
    return d


class Script:
    def __init__(self, cmd: Command) -> None:
        self.cmd = cmd
        self.times: list[float] = []

    def command(self, t: float) -> Command:
        self.times.append(t)
        return self.cmd


def follower(detector, **config) -> AgentCore:
    return build_core(RobotConfig(id="aqua-1", rank=1, role="follower", **config), detector=detector)


def frame(t: float, w: int = 320, h: int = 240) -> Frame:
    return Frame(np.full((h, w, 3), 60, np.uint8), t)


def jpeg(t: float = 0.0) -> bytes:
    ok, buf = cv2.imencode(".jpg", frame(t).image)
    assert ok
    return buf.tobytes()


def test_follower_turns_towards_the_box_and_reports_what_it_saw() -> None:
    core = follower(ScriptedDetector())
    res = None
    for k in range(10):
        res = core.step(frame(k / 15), k / 15)
    assert res.mode == "following"
    assert res.command.yaw_rate < 0  # box right of centre → turn right
    assert res.detection == Detection(Box(0.7, 0.5, 0.2, 0.1), 0.9) and res.detections == 1
    assert res.track is not None and res.track.stale_s == 0.0
    assert res.track.box.cx == pytest.approx(0.7, abs=0.01)
    assert res.errors.x == pytest.approx(res.track.box.cx - 0.5)
    assert set(res.timings_ms) >= {"decode", "detect", "track", "servo"}


def test_leader_without_predecessor_runs_the_mission_from_its_first_call() -> None:
    mission = Script(Command(yaw_rate=0.1, forward=0.6))
    core = build_core(RobotConfig(id="aqua-0", rank=0, role="leader"))
    assert core.detector is None and core.mission is None
    core.mission = mission
    assert core.tick(100.0) == mission.cmd
    res = core.step(frame(100.5), 100.5)
    assert res.mode == "leading" and res.command == mission.cmd
    assert mission.times == [0.0, 0.5]


def test_a_follower_that_loses_its_predecessor_keeps_following_by_sight() -> None:
    # Membership loses the robot ahead (or the whole link): vision still drives the servo, the track
    # goes on unbroken, and regaining the robot ahead changes the mode back without a reset.
    core = follower(ScriptedDetector())
    for k in range(5):
        linked = core.step(frame(k / 15), k / 15)
    core.set_context(False, None)
    alone = [core.step(frame(k / 15), k / 15) for k in range(5, 10)]
    assert linked.mode == "following" and {r.mode for r in alone} == {"following-by-sight"}
    assert all(not r.command.is_zero() for r in alone)
    assert {r.track.track_id for r in alone} == {linked.track.track_id}
    core.set_context(True, None)
    back = core.step(frame(10 / 15), 10 / 15)
    assert back.mode == "following" and back.track.track_id == linked.track.track_id


def test_a_follower_alone_follows_what_it_sees_and_stops_when_vision_loses_it() -> None:
    boxes = [Detection(Box(0.7, 0.5, 0.2, 0.1), 0.9)]
    core = follower(ScriptedDetector(lambda t: boxes if t < 1.0 else []))
    core.set_context(False, None)  # started alone (a recorded video): nobody in the roster
    seen = [core.step(frame(k / 15), k / 15) for k in range(15)]
    assert {r.mode for r in seen[3:]} == {"following-by-sight"} and not seen[-1].command.is_zero()
    coasting = core.step(frame(2.0), 2.0)
    assert coasting.mode == "following-by-sight" and coasting.track is not None and coasting.detection is None
    lost = core.step(frame(3.2), 3.2)  # no box for more than stop_after_s (2 s)
    assert lost.mode == "orphaned" and lost.command.is_zero()


def test_a_follower_never_runs_the_mission() -> None:
    core = follower(ScriptedDetector(lambda t: []))
    core.mission = Script(Command(yaw_rate=0.1, forward=0.6))
    core.set_context(False, None)
    for k in range(50):
        res = core.step(frame(k / 15), k / 15)
        assert res.mode != "leading" and res.command.is_zero()
    assert core.mission.times == []


def test_without_frames_the_command_holds_then_stops_after_two_seconds() -> None:
    core = follower(ScriptedDetector())
    for k in range(10):
        core.step(frame(k / 15), k / 15)
    last = 9 / 15
    assert not core.tick(last + 0.5).is_zero()
    assert core.tick(last + 2.05).is_zero()
    assert core.mode == "stopped"


def test_feed_forward_reaches_the_servo() -> None:
    from dataclasses import replace

    from convoy.control.settings import FeedForwardSettings, ServoSettings

    servo = replace(ServoSettings(), feedforward=FeedForwardSettings(enabled=True, ramp_s=0.0))
    box = [Detection(Box(0.5, 0.5, 0.245, 0.245), 0.9)]  # the desired area: no area error
    plain = follower(ScriptedDetector(lambda t: box), servo=servo)
    ff = follower(ScriptedDetector(lambda t: box), servo=servo)
    ff.set_context(True, AheadState(forward=0.5, yaw_rate=0.0, vertical=0.0, stamp=0.0))
    assert ff.step(frame(0.0), 0.0).command.forward > plain.step(frame(0.0), 0.0).command.forward


@pytest.mark.parametrize(
    ("make_core", "feed", "counter"),
    [
        (
            lambda: follower(ScriptedDetector()),
            lambda c, t: c.step_encoded(b"\xff\xd8 not a jpeg", t, t),
            "corrupt_frame",
        ),
        (lambda: follower(ScriptedDetector()), lambda c, t: c.step_encoded(b"", t, t), "corrupt_frame"),
        (lambda: follower(ScriptedDetector()), lambda c, t: c.step(frame(t, 640, 480), t), "wrong_size"),
        (lambda: follower(RaisingDetector()), lambda c, t: c.step(frame(t), t), "detector_error"),
        (
            lambda: follower(ScriptedDetector(lambda t: [nan_detection()])),
            lambda c, t: c.step(frame(t), t),
            "detector_invalid",
        ),
        (
            lambda: follower(ScriptedDetector(lambda t: ["garbage", None])),
            lambda c, t: c.step(frame(t), t),
            "detector_invalid",
        ),
    ],
)
def test_bad_input_is_counted_and_the_command_holds_then_stops(make_core, feed, counter: str) -> None:
    core = make_core()
    good = follower(ScriptedDetector())
    # A good start where the detector can see (not for the broken detectors: they never see).
    if counter in ("corrupt_frame", "wrong_size"):
        for k in range(10):
            core.step(frame(k / 15), k / 15)
    t0 = 10 / 15
    results = [feed(core, t0 + k / 15) for k in range(60)]
    assert core.counters[counter] == 60
    for r in results:
        assert all(math.isfinite(v) for v in r.command.as_tuple())
        assert abs(r.command.yaw_rate) <= core.servo.settings.yaw.max_output
        assert 0 <= r.command.forward <= core.servo.settings.forward.max_output
        assert (r.issue or "").startswith(counter)
    # Holds on the prediction at first (if it had a box), and is stopped 2 s after the last box.
    assert results[-1].command.is_zero() and results[-1].mode == "stopped"
    if counter in ("corrupt_frame", "wrong_size"):
        assert not results[0].command.is_zero()
    # The core keeps working once good frames come again.
    t1 = t0 + 5.0
    for k in range(5):
        res = good.step(frame(t1 + k / 15), t1 + k / 15)
    assert res.mode == "following"


def test_good_jpeg_decodes_and_runs_the_pipeline() -> None:
    det = ScriptedDetector()
    core = follower(det)
    ticks = itertools.count()
    core.clock = lambda: next(ticks) * 1e-3  # every clock read is 1 ms later
    res = core.step_encoded(jpeg(), 0.0, 0.01)
    assert det.calls == 1 and res.mode == "following" and res.issue is None
    assert res.timings_ms["decode"] == pytest.approx(1.0)
    assert res.stamp == 0.0


def test_out_of_order_frames_are_dropped() -> None:
    det = ScriptedDetector()
    core = follower(det)
    core.step(frame(1.0), 1.0)
    res = core.step(frame(0.5), 1.1)
    assert core.counters["out_of_order"] == 1 and det.calls == 1 and res.issue == "out_of_order"


def test_non_finite_now_is_rejected() -> None:
    with pytest.raises(ValueError, match="finite"):
        follower(ScriptedDetector()).tick(float("inf"))
