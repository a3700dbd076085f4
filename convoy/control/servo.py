"""The image-based visual servo of the paper's §V: a box in, a bounded 5-DOF command out.

:class:`VisualServo` keeps the robot ahead centred in the image and at the desired size:

* ``ex = cx − ½`` → yaw rate through a PID (the robot turns towards the box; a positive yaw rate
  turns left, so a box right of centre gives a negative rate);
* ``ey = cy − ½`` → vertical speed (a box below centre makes the robot descend);
* the area error (linear ``(A*−A)/A*`` or log ``½·ln(A*/A)``) → forward speed, zero whenever the
  box is larger than desired: the robot never reverses;
* pitch and roll rates are zero (the paper leaves them to the robot's autopilot).

Every axis saturates, integrates only while that does not push further into saturation (and
within ``integral_limit``), ignores errors inside its dead zone, and is rate limited. While the box
is only predicted (``track.stale_s`` > 0) the commands are scaled down from ``coast_full_s`` to
zero at ``stop_after_s`` (``coast_decay``); from ``stop_after_s`` without a box every command is
zero, as in the paper. While the box centre is more than ``align_full`` off the image centre (in
either axis) the area loop's forward push is scaled down, to none at ``align_zero``, and its integral
does not grow: swimming on towards a robot well above, below or beside the line of sight closes the
range by passing under, over or by it, so the servo brings it back towards the axis first. With
``search.enabled`` the robot instead turns towards the side where it
last saw the box for at most ``search.duration_s``, then stops. With ``feedforward.enabled`` the
robot ahead's own forward speed and yaw rate (:class:`AheadState`) are added while vision holds the
track. ``command`` never returns NaN and never exceeds the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from convoy.control.settings import PIDSettings, ServoSettings
from convoy.types import Command, ServoErrors, Track


@dataclass(frozen=True, slots=True)
class AheadState:
    """What the robot ahead reports about itself: its commanded speeds and when (seconds)."""

    forward: float
    yaw_rate: float
    vertical: float
    stamp: float

    def usable(self, now: float, max_age_s: float) -> bool:
        """Finite, and no older than ``max_age_s`` at ``now``."""
        vals = (self.forward, self.yaw_rate, self.vertical, self.stamp)
        return all(math.isfinite(v) for v in vals) and 0.0 <= now - self.stamp <= max_age_s


@dataclass(frozen=True, slots=True)
class ServoOutput:
    """A command with the errors it came from and what the servo was doing.

    ``mode`` is ``following`` (a box drives the command), ``searching`` or ``stopped``;
    ``saturated`` flags (yaw, vertical, forward) at their limit.
    """

    command: Command
    errors: ServoErrors
    mode: str
    saturated: tuple[bool, bool, bool] = (False, False, False)


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def _slew(prev: float, target: float, axis: PIDSettings, dt: float, lo: float | None = None) -> float:
    """``target`` moved from ``prev`` by at most ``axis.rate_limit``·``dt`` (0: unlimited), then kept
    within ``lo`` (default −max_output) … ``axis.max_output``."""
    if axis.rate_limit > 0:
        step = axis.rate_limit * dt
        target = _clamp(target, prev - step, prev + step)
    return _clamp(target, -axis.max_output if lo is None else lo, axis.max_output)


def _dead(e: float, dz: float) -> float:
    if dz <= 0:
        return e
    return math.copysign(max(0.0, abs(e) - dz), e)


class PID:
    """One PID axis (see :class:`~convoy.control.settings.PIDSettings`); outputs within ±max_output."""

    def __init__(self, s: PIDSettings) -> None:
        self.s = s
        self.lo = -s.max_output
        self.hi = s.max_output
        self.reset()

    def reset(self) -> None:
        """Forget the integral, the derivative and the last output."""
        self.integral = 0.0  # in output units (ki·∫e)
        self.derivative = 0.0
        self.last_error: float | None = None

    def step(self, error: float, dt: float, *, allow_integral: bool = True) -> tuple[float, bool]:
        """The output for ``error`` after ``dt`` seconds, and whether it saturated."""
        s = self.s
        e = _dead(error, s.dead_zone)
        if dt > 0 and self.last_error is not None and s.kd > 0:
            tf = s.kd / (max(s.kp, 1e-9) * s.derivative_n)
            self.derivative = (tf * self.derivative + s.kd * (e - self.last_error)) / (tf + dt)
        if dt > 0 or self.last_error is None:
            self.last_error = e
        unsat = s.kp * e + self.integral + self.derivative
        if allow_integral and dt > 0 and s.ki > 0:
            # Conditional integration: not while the output is saturated in the error's direction.
            if not ((unsat >= self.hi and e > 0) or (unsat <= self.lo and e < 0)):
                lim = s.integral_limit
                self.integral = _clamp(self.integral + s.ki * e * dt, -lim, lim)
        u = s.kp * e + self.integral + self.derivative
        sat = u >= self.hi or u <= self.lo
        return _clamp(u, self.lo, self.hi), sat


class VisualServo:
    """Box → 5-DOF command at the servo rate (see the module docstring). Call with increasing ``now``."""

    def __init__(self, settings: ServoSettings | None = None) -> None:
        self.settings = settings if settings is not None else ServoSettings()
        s = self.settings
        self.yaw = PID(s.yaw)
        self.vertical = PID(s.vertical)
        self.forward = PID(s.forward)
        self.reset()

    def reset(self) -> None:
        """Zero command, forget the integrals and the last box."""
        self._drop_track()
        self._last_now: float | None = None
        self._last_box_t: float | None = None
        self._last_ex = 0.0
        self._last_cmd = Command.zero()
        self._track_start: float | None = None

    def _drop_track(self) -> None:
        """Forget the track and every axis's integral and derivative."""
        for pid in (self.yaw, self.vertical, self.forward):
            pid.reset()
        self._track_id = None

    # -- errors ---------------------------------------------------------------------------------
    def errors(self, track: Track) -> ServoErrors:
        """``(x, y, area)`` of a track's box (image fractions, see the module docstring)."""
        b = track.box
        ex = _clamp(b.cx - 0.5, -1.0, 1.0)
        ey = _clamp(b.cy - 0.5, -1.0, 1.0)
        area = max(b.w * b.h, 1e-6)
        desired = self.settings.desired_area
        if self.settings.area_error == "log":
            ea = _clamp(0.5 * math.log(desired / area), -3.0, 3.0)
        else:
            ea = _clamp((desired - area) / desired, -10.0, 1.0)
        return ServoErrors(ex, ey, ea)

    # -- command --------------------------------------------------------------------------------
    def command(self, track: Track | None, now: float, ahead_state: AheadState | None = None) -> ServoOutput:
        """The command at ``now`` for the tracker's belief ``track`` (None: no box)."""
        if not math.isfinite(now):
            raise ValueError(f"servo time must be finite, got {now!r}")
        s = self.settings
        # The first call acts as if one command period had passed since the (zero) last command.
        dt = 1.0 / s.rate_hz if self._last_now is None else _clamp(now - self._last_now, 0.0, 1.0)
        self._last_now = now if self._last_now is None else max(now, self._last_now)

        if track is not None and track.stale_s < s.stop_after_s:
            self._last_box_t = now - track.stale_s
            return self._follow(track, now, dt, ahead_state)

        lost_for = None if self._last_box_t is None else now - self._last_box_t
        if s.search.enabled and lost_for is not None and lost_for < s.stop_after_s + s.search.duration_s:
            return self._search(dt)
        return self._stop()

    def _stop(self) -> ServoOutput:
        self._drop_track()
        self._last_cmd = Command.zero()
        return ServoOutput(Command.zero(), ServoErrors(), "stopped")

    def _search(self, dt: float) -> ServoOutput:
        s = self.settings
        self._drop_track()
        # Turn towards the side the box was last on (box right of centre → turn right, negative).
        target_yaw = -math.copysign(s.search.yaw_rate, self._last_ex if self._last_ex != 0 else 1.0)
        yaw = _slew(self._last_cmd.yaw_rate, target_yaw, s.yaw, dt)
        fwd = _slew(self._last_cmd.forward, s.search.forward, s.forward, dt, lo=0.0)
        cmd = Command(yaw_rate=yaw, forward=fwd)
        self._last_cmd = cmd
        return ServoOutput(cmd, ServoErrors(), "searching")

    def _aligned(self, ex: float, ey: float) -> float:
        """How far the area loop may push forward with the box centre off by ``(ex, ey)``: 0 … 1."""
        s = self.settings
        off = max(abs(ex), abs(ey))
        if s.align_full <= 0 or off <= s.align_full:
            return 1.0
        return _clamp((s.align_zero - off) / (s.align_zero - s.align_full), 0.0, 1.0)

    def _follow(self, track: Track, now: float, dt: float, ahead: AheadState | None) -> ServoOutput:
        s = self.settings
        if track.track_id != self._track_id:
            self._track_id = track.track_id
            self._track_start = now - track.stale_s
            for pid in (self.yaw, self.vertical, self.forward):
                pid.derivative = 0.0
                pid.last_error = None
        errors = self.errors(track)
        ex, ey, ea = errors.x, errors.y, errors.area
        self._last_ex = ex

        # Staged loss handling: full gains while fresh, then fade to zero at stop_after_s.
        scale = 1.0
        if s.coast_decay and track.stale_s > s.coast_full_s:
            span = s.stop_after_s - s.coast_full_s
            scale = _clamp(1.0 - (track.stale_s - s.coast_full_s) / span, 0.0, 1.0) if span > 0 else 0.0
        fresh = track.stale_s <= 0.0
        aligned = self._aligned(ex, ey)
        integrate_forward = fresh and aligned >= 1.0

        ff = s.feedforward
        use_ff = ff.enabled and ahead is not None and ahead.usable(now, ff.max_age_s)
        ramp = 1.0
        if use_ff and ff.ramp_s > 0 and self._track_start is not None:
            ramp = _clamp((now - self._track_start) / ff.ramp_s, 0.0, 1.0)

        yaw_u, yaw_sat = self.yaw.step(ex, dt, allow_integral=fresh)
        yaw = -yaw_u
        vert_u, vert_sat = self.vertical.step(ey, dt, allow_integral=fresh)
        vertical = -vert_u
        if use_ff:
            assert ahead is not None
            ff_fwd = ramp * ff.forward_gain * max(0.0, ahead.forward)
            yaw += ramp * ff.yaw_gain * ahead.yaw_rate
            # With feed-forward the area loop trims the robot ahead's speed: it may slow down below
            # it when too close, never reverse.
            self.forward.lo = -s.forward.max_output
            fwd_u, fwd_sat = self.forward.step(ea, dt, allow_integral=integrate_forward)
            forward = ff_fwd + (aligned * fwd_u if fwd_u > 0 else fwd_u)
        else:
            # The paper: no forward motion while the box is larger than desired. The PID's floor is
            # 0, so its integral winds down only until the output reaches zero (anti-windup).
            self.forward.lo = 0.0
            fwd_u, fwd_sat = self.forward.step(ea, dt, allow_integral=integrate_forward)
            forward = aligned * fwd_u if ea > 0 else 0.0

        yaw *= scale
        vertical *= scale
        forward *= scale
        yaw = _slew(self._last_cmd.yaw_rate, yaw, s.yaw, dt)
        vertical = _slew(self._last_cmd.vertical, vertical, s.vertical, dt)
        forward = _slew(self._last_cmd.forward, forward, s.forward, dt, lo=0.0)
        if ea <= 0 and not use_ff:
            forward = 0.0  # at once, not slewed: the paper's rule
        cmd = Command(yaw_rate=yaw, forward=forward, vertical=vertical)
        self._last_cmd = cmd
        return ServoOutput(cmd, errors, "following", (yaw_sat, vert_sat, fwd_sat))
