"""Frames, rotations and poses shared by the dynamics, the camera model and the renderer.

World frame: x forward/north, y left/west, z up (depth = −z). Body frame: x forward, y left, z up.
Attitude (roll, pitch, yaw) composes as ``R = Rz(yaw) · Ry(−pitch) · Rx(roll)`` so that positive
pitch lifts the nose and positive roll lowers the right (−y) side. Cameras use the OpenCV frame
(x right, y down, z along the optical axis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BODY_FROM_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Columns are the OpenCV camera axes (right, down, forward) written in the body frame."""


def rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """World-from-body rotation matrix for the attitude convention of this module."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(-pitch), math.sin(-pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def wrap_angle(a: float) -> float:
    """The angle in [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True, slots=True)
class Pose:
    """A body's pose in the world and its velocities.

    ``x, y, z`` metres in the world frame (z up, so depth is ``-z``); ``roll, pitch, yaw`` radians;
    ``u, v, w`` the velocity over ground in the body frame (forward, left, up), m/s;
    ``p, q, r`` the roll, pitch and yaw rates, rad/s (same signs as the angles).
    """

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    u: float = 0.0
    v: float = 0.0
    w: float = 0.0
    p: float = 0.0
    q: float = 0.0
    r: float = 0.0

    @property
    def depth(self) -> float:
        return -self.z

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])

    def rotation(self) -> np.ndarray:
        """World-from-body rotation."""
        return rotation(self.roll, self.pitch, self.yaw)


@dataclass(frozen=True, slots=True)
class CameraPose:
    """Where a camera is: optical centre in the world and the world-from-camera (OpenCV) rotation,
    plus its angular rate in the camera frame (rad/s, for motion blur) and linear speed (m/s)."""

    position: np.ndarray
    rotation: np.ndarray
    angular_rate: tuple[float, float, float] = (0.0, 0.0, 0.0)
    speed: float = 0.0

    @property
    def depth(self) -> float:
        return float(-self.position[2])

    @classmethod
    def looking(cls, position: np.ndarray, yaw: float, pitch: float = 0.0, roll: float = 0.0) -> CameraPose:
        """A camera at ``position`` whose optical axis has the given heading and elevation (pitch up +)."""
        return cls(np.asarray(position, float), rotation(roll, pitch, yaw) @ BODY_FROM_CAMERA)


def camera_pose(
    body: Pose, mount_offset: tuple[float, ...], mount_pitch_deg: float, wobble: tuple[float, float] = (0.0, 0.0)
) -> CameraPose:
    """The pose of a camera mounted on ``body`` (offset in body frame, tilted up by ``mount_pitch_deg``).

    ``wobble`` adds (roll, pitch) radians of gait oscillation to the body's attitude.
    """
    r_wb = rotation(body.roll + wobble[0], body.pitch + wobble[1], body.yaw)
    pos = body.position + r_wb @ np.asarray(mount_offset, float)
    r_bm = rotation(0.0, math.radians(mount_pitch_deg), 0.0)
    r_wc = r_wb @ r_bm @ BODY_FROM_CAMERA
    # body rates (roll about x, pitch about y-up-nose, yaw about z) in camera axes
    omega_body = np.array([body.p, -body.q, body.r])
    omega_cam = (r_bm @ BODY_FROM_CAMERA).T @ omega_body
    speed = math.sqrt(body.u**2 + body.v**2 + body.w**2)
    return CameraPose(pos, r_wc, (float(omega_cam[0]), float(omega_cam[1]), float(omega_cam[2])), speed)
