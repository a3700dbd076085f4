"""The leader's mission: an open-loop script of manoeuvres turned into commands by time.

:class:`Mission` expands the manoeuvre list (each repeated ``repeat`` times, with rates and speeds
jittered by ±``jitter`` from the seed) into a command timeline sampled every ``STEP_S`` seconds,
built lazily as later times are asked for, so ``command(t)`` is a pure function of ``t`` and the
seed. The leader has no pose sensor: ``waypoints`` are reached by dead reckoning of the mission's
own commands (ignoring body lags and currents, as a real leader would have to). Commands are
slew-limited (a change of 0.3 rad/s or 0.7 m/s takes ``ramp_s``) so no rate ever steps. Depth manoeuvres alternate down
and up. With ``loop`` the script restarts (with fresh jitter) when it ends; otherwise the command
is zero from then on.

The timeline is a sliding window (``WINDOW_S``, 60 s, behind the latest time asked for), so a leader that
swims for days holds a few MB, not a day of commands; a time older than the window is rebuilt from
the seed (the same commands: the timeline is a pure function of the seed).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import numpy as np

from convoy.sim.geometry import wrap_angle
from convoy.sim.settings import DEFAULT_MISSION, ManoeuvreSettings, MissionSettings
from convoy.types import Command

STEP_S = 0.05
"""Resolution of the command timeline, s."""
WINDOW_S = 60.0
"""How much of the timeline is kept behind the latest time asked for, s."""
_WINDOW = int(WINDOW_S / STEP_S)

_Cmd = tuple[float, float, float, float, float]  # yaw_rate, pitch_rate, roll_rate, forward, vertical
_SLEW_FULL = (0.3, 0.3, 0.3, 0.7, 0.2)  # a change this big takes ramp_s at most (rad/s, m/s)


class Mission:
    """The leader's scripted commands; ``command(t)`` for ``t`` seconds since the mission started."""

    def __init__(
        self,
        manoeuvres: Sequence[ManoeuvreSettings] | MissionSettings = DEFAULT_MISSION,
        seed: int = 0,
        *,
        loop: bool = True,
        ramp_s: float = 1.5,
    ) -> None:
        if isinstance(manoeuvres, MissionSettings):
            loop, ramp_s, manoeuvres = manoeuvres.loop, manoeuvres.ramp_s, manoeuvres.manoeuvres
        self.manoeuvres = tuple(manoeuvres)
        if not self.manoeuvres:
            raise ValueError("a mission needs at least one manoeuvre, got none")
        self.loop = loop
        self.ramp_s = ramp_s
        self._seed = seed
        self._restart()

    def _restart(self) -> None:
        """Start the timeline from t = 0 (again): the same seed gives the same commands."""
        self._rng = np.random.default_rng(self._seed)
        self._timeline: list[_Cmd] = []
        self._kinds: list[str] = []
        self._base = 0  # timeline index of self._timeline[0] (the window's start)
        # dead-reckoned pose of the leader (x, y, yaw), relative to where the mission started
        self._x = self._y = self._yaw = 0.0
        self._depth_sign = -1.0  # first depth change goes down
        self._gen = self._generate()
        self._done = False

    def _index(self, t: float) -> int | None:
        """Position in ``self._timeline`` of time ``t`` ≥ 0, extending and sliding the window; None past the end."""
        i = int(t / STEP_S)
        if i < self._base:
            self._restart()
        while self._base + len(self._timeline) <= i and not self._done:
            self._extend()
        if len(self._timeline) > 2 * _WINDOW and i - self._base > _WINDOW:
            drop = min(len(self._timeline) - _WINDOW, i - self._base - _WINDOW)
            del self._timeline[:drop], self._kinds[:drop]
            self._base += drop
        j = i - self._base
        return j if j < len(self._timeline) else None

    def command(self, t: float) -> Command:
        """The command at time ``t`` (s since the start); zero before 0 and after a non-looping end."""
        if t < 0:
            return Command.zero()
        j = self._index(t)
        return Command.zero() if j is None else Command(*self._timeline[j])

    def manoeuvre_at(self, t: float) -> str:
        """The kind of manoeuvre running at ``t`` ("" outside the script)."""
        j = self._index(max(t, 0.0))
        return "" if j is None else self._kinds[j]

    @property
    def period_s(self) -> float:
        """Length of one pass of the script, s (figure eights as 4π/yaw_rate, waypoints at most duration)."""
        total = 0.0
        for m in self.manoeuvres:
            d = 4 * math.pi / abs(m.yaw_rate) if m.kind == "figure8" and m.yaw_rate else m.duration_s
            total += d * m.repeat
        return total

    # -- timeline construction ---------------------------------------------------------------

    def _extend(self) -> None:
        try:
            kind, cmd = next(self._gen)
        except StopIteration:
            self._done = True
            return
        self._kinds.append(kind)
        self._timeline.append(cmd)
        yaw_rate, _, _, fwd, _ = cmd
        self._yaw = wrap_angle(self._yaw + yaw_rate * STEP_S)
        self._x += fwd * math.cos(self._yaw) * STEP_S
        self._y += fwd * math.sin(self._yaw) * STEP_S

    def _generate(self) -> Iterator[tuple[str, _Cmd]]:
        last = [0.0] * 5
        slew = [s * STEP_S / self.ramp_s if self.ramp_s > 0 else math.inf for s in _SLEW_FULL]
        while True:
            for m in self.manoeuvres:
                for _ in range(m.repeat):
                    for cmd in self._run(m):
                        for k in range(5):
                            last[k] += min(max(cmd[k] - last[k], -slew[k]), slew[k])
                        yield m.kind, tuple(last)  # type: ignore[misc]
            if not self.loop:
                return

    def _jit(self, m: ManoeuvreSettings, value: float) -> float:
        return value * (1.0 + m.jitter * self._rng.uniform(-1.0, 1.0))

    def _run(self, m: ManoeuvreSettings) -> Iterator[_Cmd]:
        steps = max(1, round(m.duration_s / STEP_S))
        speed = self._jit(m, m.speed)
        rate = self._jit(m, m.yaw_rate)
        if m.kind == "straight":
            for _ in range(steps):
                yield (0.0, 0.0, 0.0, speed, 0.0)
        elif m.kind == "turn":
            for _ in range(steps):
                yield (rate, 0.0, 0.0, speed, 0.0)
        elif m.kind == "depth":
            vertical = self._depth_sign * self._jit(m, m.vertical)
            self._depth_sign = -self._depth_sign
            for _ in range(steps):
                yield (0.0, 0.0, 0.0, speed, vertical)
        elif m.kind == "figure8":
            half = max(1, round(2 * math.pi / max(abs(rate), 1e-3) / STEP_S))
            for sign in (1.0, -1.0):
                for _ in range(half):
                    yield (sign * rate, 0.0, 0.0, speed, 0.0)
        elif m.kind == "waypoints":
            max_rate = abs(rate) if rate else 0.2
            points = []
            for _ in range(m.count):
                rad = m.radius_m * math.sqrt(self._rng.uniform(0.05, 1.0))
                ang = self._rng.uniform(-math.pi, math.pi)
                points.append((rad * math.cos(ang), rad * math.sin(ang)))
            n = 0
            for px, py in points:
                while n < steps:
                    dx, dy = px - self._x, py - self._y
                    if math.hypot(dx, dy) < 1.0:
                        break
                    err = wrap_angle(math.atan2(dy, dx) - self._yaw)
                    yaw_rate = min(max(1.0 * err, -max_rate), max_rate)
                    fwd = speed * max(0.25, math.cos(err))
                    n += 1
                    yield (yaw_rate, 0.0, 0.0, fwd, 0.0)
        else:  # pragma: no cover - settings restrict the kinds
            raise ValueError(f"unknown manoeuvre kind {m.kind!r}")
