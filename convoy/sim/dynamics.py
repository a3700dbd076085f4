"""Body dynamics: an emulated Aqua 5-DOF autopilot (first-order lags) on rigid-body kinematics.

Per fixed step ``h`` for each commanded DOF k: the command is saturated to the body's limits, and
the realised rate or speed follows it, ``x_k ← x_k + (c_k − x_k)·(1 − e^(−h/τ_k))``. Forward speed
through the water also feels quadratic drag ``−k|u|u`` with the thrust feeding ``k|c|c`` forward, so a
held command is reached while a released one decays faster than the lag alone (coasting); hard
turns cost ``turn_speed_loss`` of the speed. Roll and pitch are pulled to level by the restoring
rates. Kinematics: attitude integrates the Euler rates; position integrates
``R(attitude)·[u_eff, 0, w] + v_current``, the Fossen relative-velocity model with no sway. The
water column bounds the position: a body rests on the sea floor or at the surface
(:meth:`Body.keep_between`) rather than passing through either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from convoy.sim.geometry import Pose, rotation, wrap_angle
from convoy.sim.settings import BodySettings
from convoy.types import Command


@dataclass
class BodyState:
    """The integrated state of one body (mutable; owned by :class:`Body`)."""

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    rates: np.ndarray = field(default_factory=lambda: np.zeros(3))  # roll, pitch, yaw rates
    forward: float = 0.0  # through the water, body x
    vertical: float = 0.0  # through the water, body z
    ground_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))


class Body:
    """One simulated robot body; :meth:`step` integrates one fixed step under a command and a current."""

    def __init__(self, settings: BodySettings, state: BodyState | None = None) -> None:
        self.settings = settings
        self.state = state or BodyState()

    def saturate(self, cmd: Command) -> tuple[float, float, float, float, float]:
        """The command clipped to the body's limits: (yaw_rate, pitch_rate, roll_rate, forward, vertical)."""
        s = self.settings
        return (
            min(max(cmd.yaw_rate, -s.max_yaw_rate), s.max_yaw_rate),
            min(max(cmd.pitch_rate, -s.max_pitch_rate), s.max_pitch_rate),
            min(max(cmd.roll_rate, -s.max_roll_rate), s.max_roll_rate),
            min(max(cmd.forward, -s.max_reverse), s.max_forward),
            min(max(cmd.vertical, -s.max_vertical), s.max_vertical),
        )

    def step(self, cmd: Command, h: float, current: np.ndarray) -> None:
        """Advance by ``h`` seconds under ``cmd`` (already the held or zero command) in ``current`` (world m/s)."""
        s, st = self.settings, self.state
        yaw_c, pitch_c, roll_c, fwd_c, vert_c = self.saturate(cmd)
        k = lambda tau: 1.0 - math.exp(-h / tau)  # noqa: E731
        st.rates[2] += (yaw_c - st.rates[2]) * k(s.tau_yaw)
        st.rates[1] += (pitch_c - st.rates[1]) * k(s.tau_pitch)
        st.rates[0] += (roll_c - st.rates[0]) * k(s.tau_roll)
        drag = s.drag_per_m
        u = st.forward
        u += (fwd_c - u) * k(s.tau_forward) + h * drag * (abs(fwd_c) * fwd_c - abs(u) * u)
        st.forward = u
        st.vertical += (vert_c - st.vertical) * k(s.tau_vertical)

        roll_rate = st.rates[0] - s.roll_restoring * st.roll
        pitch_rate = st.rates[1] - s.pitch_restoring * st.pitch
        st.roll = min(max(st.roll + roll_rate * h, -math.radians(s.max_roll_deg)), math.radians(s.max_roll_deg))
        st.pitch = min(max(st.pitch + pitch_rate * h, -math.radians(s.max_pitch_deg)), math.radians(s.max_pitch_deg))
        st.yaw = wrap_angle(st.yaw + st.rates[2] * h)

        loss = 1.0 - s.turn_speed_loss * min(1.0, (st.rates[2] / s.max_yaw_rate) ** 2)
        r = rotation(st.roll, st.pitch, st.yaw)
        water_rel = r @ np.array([st.forward * loss, 0.0, st.vertical])
        st.ground_velocity = water_rel + current
        st.position = st.position + st.ground_velocity * h

    def keep_between(self, z_low: float, z_high: float) -> None:
        """Hold the body's height within [``z_low``, ``z_high``] (m, up positive), stopping its vertical
        motion over ground where it meets a bound."""
        st = self.state
        z = float(st.position[2])
        if z < z_low or z > z_high:
            st.position[2] = min(max(z, z_low), z_high)
            st.ground_velocity[2] = 0.0

    def pose(self) -> Pose:
        """The current pose, with velocities over ground in the body frame."""
        st = self.state
        r = rotation(st.roll, st.pitch, st.yaw)
        v = r.T @ st.ground_velocity
        return Pose(*map(float, st.position), st.roll, st.pitch, st.yaw, *map(float, v), *map(float, st.rates))
