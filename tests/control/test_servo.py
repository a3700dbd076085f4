"""The visual servo: the paper's rules, the extras, and bounded finite commands for any input."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from convoy.config import load_robot
from convoy.control.servo import PID, AheadState, VisualServo
from convoy.control.settings import FeedForwardSettings, PIDSettings, SearchSettings, ServoSettings
from convoy.settings import ConfigError, build
from convoy.types import Box, Track


def track(cx: float = 0.5, cy: float = 0.5, area: float = 0.06, stale: float = 0.0, tid: int = 1) -> Track:
    side = math.sqrt(area)
    return Track(Box(cx, cy, side, side), (0.0, 0.0, 0.0, 0.0), stale, 0.01, tid, 0.9)


PAPER = ServoSettings(coast_decay=False, area_error="linear", align_full=0.0)


@pytest.mark.parametrize(
    ("cx", "cy", "yaw_sign", "vertical_sign"),
    [
        (0.8, 0.5, -1, 0),  # box right of centre → turn right (negative yaw rate)
        (0.2, 0.5, 1, 0),
        (0.5, 0.8, 0, -1),  # box below centre → descend
        (0.5, 0.2, 0, 1),
        (0.5, 0.5, 0, 0),
    ],
)
def test_centre_errors_turn_and_climb_towards_the_box(cx: float, cy: float, yaw_sign: int, vertical_sign: int) -> None:
    servo = VisualServo(PAPER)
    out = servo.command(track(cx, cy), 0.0)
    assert out.mode == "following"
    assert math.copysign(1, out.command.yaw_rate) == yaw_sign if yaw_sign else out.command.yaw_rate == 0
    assert math.copysign(1, out.command.vertical) == vertical_sign if vertical_sign else out.command.vertical == 0
    assert out.command.pitch_rate == 0 and out.command.roll_rate == 0


@pytest.mark.parametrize("mode", ["linear", "log"])
@pytest.mark.parametrize(("area", "moves"), [(0.01, True), (0.059, True), (0.061, False), (0.3, False)])
def test_forward_only_when_smaller_than_desired_never_reverse(mode: str, area: float, moves: bool) -> None:
    servo = VisualServo(replace(PAPER, area_error=mode, desired_area=0.06))
    out = servo.command(track(area=area), 0.0)
    assert (out.command.forward > 0) == moves
    assert out.command.forward >= 0


def test_forward_drops_to_zero_at_once_when_too_close() -> None:
    servo = VisualServo(PAPER)
    for k in range(30):
        servo.command(track(area=0.01), k * 0.1)
    assert servo.command(track(area=0.01), 3.0).command.forward > 0.3
    assert servo.command(track(area=0.2), 3.1).command.forward == 0.0


def test_every_command_zero_after_stop_after_s_without_a_box() -> None:
    servo = VisualServo(PAPER)
    servo.command(track(0.9, 0.9, 0.01), 0.0)
    assert not servo.command(track(0.9, 0.9, 0.01, stale=1.9), 1.9).command.is_zero()
    out = servo.command(track(0.9, 0.9, 0.01, stale=2.0), 2.0)
    assert out.command.is_zero() and out.mode == "stopped"
    out = servo.command(None, 2.5)
    assert out.command.is_zero() and out.mode == "stopped"


def test_coast_decay_fades_commands_while_the_box_is_only_predicted() -> None:
    servo = VisualServo(replace(ServoSettings(), coast_full_s=0.5, stop_after_s=2.0))
    yaws = []
    for k, stale in enumerate((0.0, 0.5, 1.0, 1.5, 1.9)):
        yaws.append(abs(servo.command(track(0.8, stale=stale), k * 0.1).command.yaw_rate))
    # Constant error: the yaw rate ramps up by the rate limit, then fades with staleness.
    assert yaws[-1] < yaws[-2] < yaws[-3]
    assert yaws[-1] < 0.1 * max(yaws)


def test_search_turns_towards_the_last_side_then_stops() -> None:
    s = replace(PAPER, search=SearchSettings(enabled=True, yaw_rate=0.3, duration_s=4.0))
    servo = VisualServo(s)
    servo.command(track(0.1), 0.0)  # box on the left
    out = servo.command(None, 2.5)
    assert out.mode == "searching" and out.command.yaw_rate > 0 and out.command.forward == 0
    for k in range(26, 60):
        out = servo.command(None, k * 0.1)
    assert out.command.yaw_rate == pytest.approx(0.3)
    assert servo.command(None, 6.1).mode == "stopped"


def test_no_search_when_never_seen() -> None:
    servo = VisualServo(replace(PAPER, search=SearchSettings(enabled=True)))
    assert servo.command(None, 0.0).mode == "stopped"


def test_integral_removes_steady_state_error_and_is_bounded() -> None:
    pid = PID(PIDSettings(kp=0.0, ki=1.0, integral_limit=0.3, max_output=1.0))
    for _ in range(100):
        u, _ = pid.step(0.5, 0.1)
    assert u == pytest.approx(0.3)


def test_anti_windup_stops_integrating_when_saturated() -> None:
    pid = PID(PIDSettings(kp=2.0, ki=1.0, integral_limit=10.0, max_output=1.0))
    for _ in range(100):
        pid.step(1.0, 0.1)  # saturated: kp·e alone exceeds the limit
    assert pid.integral == pytest.approx(0.0)
    u, _ = pid.step(-0.1, 0.1)
    assert u < 0, "no stored windup delays the reversal"


def test_dead_zone_is_continuous() -> None:
    pid = PID(PIDSettings(kp=1.0, dead_zone=0.05))
    assert pid.step(0.04, 0.1)[0] == 0.0
    assert pid.step(0.06, 0.1)[0] == pytest.approx(0.01)


def test_rate_limit_bounds_the_change_per_second() -> None:
    s = replace(PAPER, yaw=replace(PAPER.yaw, rate_limit=1.0))
    servo = VisualServo(s)
    servo.command(track(0.5), 0.0)
    out = servo.command(track(1.0), 0.1)
    assert abs(out.command.yaw_rate) == pytest.approx(0.1)


def test_feed_forward_adds_the_speed_of_the_robot_ahead() -> None:
    s = replace(PAPER, feedforward=FeedForwardSettings(enabled=True, forward_gain=1.0, yaw_gain=1.0, ramp_s=0.0))
    base = VisualServo(PAPER).command(track(area=0.06), 0.0).command
    ahead = AheadState(forward=0.5, yaw_rate=0.2, vertical=0.0, stamp=0.0)
    with_ff = VisualServo(s)
    cmd = with_ff.command(track(area=0.06), 0.0, ahead).command
    assert cmd.forward > base.forward and cmd.yaw_rate > base.yaw_rate
    # A stale state of the robot ahead is ignored.
    old = AheadState(forward=0.5, yaw_rate=0.2, vertical=0.0, stamp=-5.0)
    assert VisualServo(s).command(track(area=0.06), 0.0, old).command == base


def settled_forward(s: ServoSettings, cx: float = 0.5, cy: float = 0.5, n: int = 30) -> float:
    servo = VisualServo(s)
    for k in range(n):
        out = servo.command(track(cx, cy, area=0.02), k * 0.1)
    return out.command.forward


def test_forward_push_falls_off_with_the_robot_ahead_far_off_the_line_of_sight() -> None:
    s = replace(ServoSettings(), forward=replace(ServoSettings().forward, ki=0.0))  # P only: exact halves
    centred = settled_forward(s)
    assert centred > 0.5
    assert settled_forward(s, cy=0.5 - 0.2) == pytest.approx(centred)  # within align_full: full push
    assert settled_forward(s, cy=0.5 - 0.3) == pytest.approx(0.5 * centred)  # half-way to align_zero
    assert settled_forward(s, cx=0.5 + 0.3) == pytest.approx(0.5 * centred)  # the same beside it
    assert settled_forward(s, cy=0.5 + 0.4) == 0.0
    # It still climbs towards the box, and the integral does not wind up meanwhile.
    servo = VisualServo(ServoSettings())
    for k in range(30):
        out = servo.command(track(0.5, 0.1, area=0.02), k * 0.1)
    assert out.command.vertical > 0 and out.command.forward == 0.0 and servo.forward.integral == 0.0
    # Off (the paper): no gate.
    off = replace(s, align_full=0.0)
    assert settled_forward(off, cy=0.1) == pytest.approx(settled_forward(off))


def test_settings_validation_names_the_key() -> None:
    with pytest.raises(ConfigError, match=r"robots/aqua-2.toml: servo.yaw.kp must be ≥ 0, got -3"):
        build(ServoSettings, {"yaw": {"kp": -3}}, source="robots/aqua-2.toml", prefix="servo")
    with pytest.raises(ConfigError, match="coast_full_s must be ≤"):
        build(ServoSettings, {"coast_full_s": 5.0}, source="x.toml", prefix="servo")
    with pytest.raises(ConfigError, match=r"servo.align_zero must be > servo.align_full \(0.2\), got 0.1"):
        build(ServoSettings, {"align_zero": 0.1}, source="x.toml", prefix="servo")


def test_a_partial_gain_table_keeps_the_servos_own_defaults(tmp_path) -> None:
    """``[servo.forward]`` with only ``kp`` changes kp, not the servo's ki, integral limit or slew.

    (Until 2026-12-21 a partial table fell back to the bare ``PIDSettings`` defaults: ki 0, no rate
    limit, so ``--set robots.servo.forward.kp=2.5`` silently removed the integral.)
    """
    own = ServoSettings().forward
    s = build(ServoSettings, {"forward": {"kp": 2.5}}, source="x.toml", prefix="servo")
    assert s.forward == replace(own, kp=2.5) and s.forward.ki == 0.4 and s.forward.rate_limit == 1.0
    assert s.yaw == ServoSettings().yaw
    robot = tmp_path / "aqua-1.toml"
    robot.write_text('id = "aqua-1"\nrank = 1\nrole = "follower"\n[servo.yaw]\nki = 0.5\n')
    cfg = load_robot(robot, ["servo.forward.kp=3.0"])
    assert cfg.servo.forward == replace(own, kp=3.0)
    assert cfg.servo.yaw == replace(ServoSettings().yaw, ki=0.5)


def test_non_finite_time_is_rejected() -> None:
    with pytest.raises(ValueError, match="finite"):
        VisualServo().command(None, float("nan"))


finite = st.floats(-1e6, 1e6, allow_nan=False)
box_st = st.builds(
    Box,
    cx=st.floats(-2, 3, allow_nan=False),
    cy=st.floats(-2, 3, allow_nan=False),
    w=st.floats(0, 5, allow_nan=False),
    h=st.floats(0, 5, allow_nan=False),
)
track_st = st.one_of(
    st.none(),
    st.builds(
        Track,
        box=box_st,
        velocity=st.tuples(finite, finite, finite, finite),
        stale_s=st.floats(0, 10, allow_nan=False),
        sigma=st.floats(0, 10, allow_nan=False),
        track_id=st.integers(0, 3),
        confidence=st.floats(0, 1),
    ),
)
ahead_st = st.one_of(
    st.none(),
    st.builds(
        AheadState,
        forward=st.floats(allow_nan=True, allow_infinity=True),
        yaw_rate=st.floats(allow_nan=True, allow_infinity=True),
        vertical=st.floats(allow_nan=True, allow_infinity=True),
        stamp=st.floats(-10, 100, allow_nan=False),
    ),
)
servo_st = st.builds(
    ServoSettings,
    desired_area=st.floats(0.001, 1.0),
    area_error=st.sampled_from(("linear", "log")),
    coast_decay=st.booleans(),
    align_full=st.sampled_from((0.0, 0.2)),
    search=st.builds(SearchSettings, enabled=st.booleans()),
    feedforward=st.builds(FeedForwardSettings, enabled=st.booleans(), ramp_s=st.floats(0, 5)),
)


@settings(max_examples=150, deadline=None)
@given(s=servo_st, steps=st.lists(st.tuples(st.floats(0, 1.0), track_st, ahead_st), min_size=1, max_size=40))
def test_commands_are_always_finite_and_within_limits(s: ServoSettings, steps) -> None:
    servo = VisualServo(s)
    now = 0.0
    for dt, tr, ahead in steps:
        now += dt
        out = servo.command(tr, now, ahead)
        c = out.command
        assert all(math.isfinite(v) for v in c.as_tuple())
        assert abs(c.yaw_rate) <= s.yaw.max_output + 1e-12
        assert abs(c.vertical) <= s.vertical.max_output + 1e-12
        assert 0.0 <= c.forward <= s.forward.max_output + 1e-12
        assert c.pitch_rate == 0 and c.roll_rate == 0
        assert all(math.isfinite(e) for e in (out.errors.x, out.errors.y, out.errors.area))
        if tr is None and not s.search.enabled:
            assert c.is_zero()
        if tr is not None and tr.stale_s >= s.stop_after_s and not s.search.enabled:
            assert c.is_zero()
