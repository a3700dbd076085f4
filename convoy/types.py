"""The data that crosses component boundaries: frames, boxes, detections, tracks, commands.

These are the common currency of the agent's pipeline (camera → detector → tracker → servo) and of
the simulator. Boxes are always normalised image coordinates ``(cx, cy, w, h)`` in [0, 1], centre
and size, so that nothing downstream depends on the camera resolution. Everything is a frozen
dataclass validated where it is made; numpy is the only dependency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _finite(name: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v!r}")


@dataclass(frozen=True, slots=True)
class Box:
    """A box in normalised image coordinates: centre ``(cx, cy)`` and size ``(w, h)``."""

    cx: float
    cy: float
    w: float
    h: float

    def __post_init__(self) -> None:
        _finite("Box", self.cx, self.cy, self.w, self.h)
        if self.w < 0 or self.h < 0:
            raise ValueError(f"Box size must be ≥ 0, got w={self.w}, h={self.h}")

    @property
    def area(self) -> float:
        return self.w * self.h

    def xyxy(self) -> tuple[float, float, float, float]:
        return (self.cx - self.w / 2, self.cy - self.h / 2, self.cx + self.w / 2, self.cy + self.h / 2)

    @classmethod
    def from_xyxy(cls, x0: float, y0: float, x1: float, y1: float) -> Box:
        return cls((x0 + x1) / 2, (y0 + y1) / 2, max(0.0, x1 - x0), max(0.0, y1 - y0))

    def clipped(self) -> Box:
        return Box.from_xyxy(*(min(max(v, 0.0), 1.0) for v in self.xyxy()))

    def intersection(self, other: Box) -> float:
        """The area the two boxes share."""
        ax0, ay0, ax1, ay1 = self.xyxy()
        bx0, by0, bx1, by1 = other.xyxy()
        return max(0.0, min(ax1, bx1) - max(ax0, bx0)) * max(0.0, min(ay1, by1) - max(ay0, by0))

    def iou(self, other: Box) -> float:
        inter = self.intersection(other)
        union = self.area + other.area - inter
        return inter / union if union > 0 else 0.0


@dataclass(frozen=True, slots=True)
class Detection:
    """One detector output: a box and the confidence in [0, 1] that the robot is in it."""

    box: Box
    confidence: float

    def __post_init__(self) -> None:
        _finite("Detection.confidence", self.confidence)
        if not 0.0 <= self.confidence <= 1.0:
            raise ValueError(f"Detection.confidence must be in [0, 1], got {self.confidence}")


@dataclass(frozen=True, slots=True)
class Frame:
    """A decoded camera image (H×W×3 uint8, BGR as OpenCV gives it) and when it was taken."""

    image: np.ndarray = field(repr=False)
    stamp: float
    seq: int = 0

    def __post_init__(self) -> None:
        img = self.image
        if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            shape = getattr(img, "shape", None)
            dtype = getattr(img, "dtype", type(img).__name__)
            raise ValueError(f"Frame.image must be an H×W×3 uint8 array, got shape {shape} dtype {dtype}")
        if img.shape[0] == 0 or img.shape[1] == 0:
            raise ValueError(f"Frame.image must not be empty, got shape {img.shape}")
        _finite("Frame.stamp", self.stamp)

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    @property
    def height(self) -> int:
        return int(self.image.shape[0])


@dataclass(frozen=True, slots=True)
class Track:
    """The tracker's belief about the target: a box, its rate of change and how much to trust it.

    ``stale_s`` is the time since the last detection that updated the track; ``sigma`` the standard
    deviation of the centre estimate in normalised units, so a consumer can see the box grow
    uncertain while the tracker predicts through a dropout.
    """

    box: Box
    velocity: tuple[float, float, float, float]
    stale_s: float
    sigma: float
    track_id: int
    confidence: float
    age_s: float = 0.0


@dataclass(frozen=True, slots=True)
class Command:
    """A 5-DOF body command: rates in rad/s, speeds in m/s (forward along the body, vertical up+)."""

    yaw_rate: float = 0.0
    pitch_rate: float = 0.0
    roll_rate: float = 0.0
    forward: float = 0.0
    vertical: float = 0.0

    def __post_init__(self) -> None:
        _finite("Command", *self.as_tuple())

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        return (self.yaw_rate, self.pitch_rate, self.roll_rate, self.forward, self.vertical)

    @classmethod
    def zero(cls) -> Command:
        return cls()

    def is_zero(self) -> bool:
        return not any(self.as_tuple())


@dataclass(frozen=True, slots=True)
class ServoErrors:
    """The visual servo's errors for one box (image fractions): ``x = cx − ½`` drives the yaw,
    ``y = cy − ½`` the vertical speed, ``area`` (log or linear range error) the forward speed."""

    x: float = 0.0
    y: float = 0.0
    area: float = 0.0
