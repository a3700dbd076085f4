"""A ground-truth follower for the simulator's own use (``convoy render``, dataset sequences).

It steers on the true pose of the robot ahead, which no agent ever sees: it is a stand-in that keeps
a camera pointed at its leader the way a good visual servo would, so that first-person footage and
renders can be made without the perception stack. It is not the convoy's controller.
"""

from __future__ import annotations

import math

from convoy.sim.geometry import Pose, wrap_angle
from convoy.types import Command


def pursuit_command(me: Pose, ahead: Pose, spacing_m: float = 1.75, max_yaw_rate: float = 0.6) -> Command:
    """Yaw toward the robot ahead, hold ``spacing_m`` behind it and match its depth."""
    dx, dy, dz = ahead.x - me.x, ahead.y - me.y, ahead.z - me.z
    dist = math.hypot(dx, dy)
    err = wrap_angle(math.atan2(dy, dx) - me.yaw)
    yaw_rate = max(-max_yaw_rate, min(max_yaw_rate, 1.5 * err))
    forward = max(0.0, min(0.9, 0.8 * (dist - spacing_m) + 0.6 * ahead.u)) * max(0.0, math.cos(err))
    vertical = max(-0.3, min(0.3, 0.8 * dz))
    pitch_rate = max(-0.3, min(0.3, -1.0 * me.pitch))
    return Command(yaw_rate=yaw_rate, pitch_rate=pitch_rate, forward=forward, vertical=vertical)
