"""The oracle detector: the simulation's true box of the robot ahead, with noise and random misses.

A development aid only: it lets the control loop be studied apart from the learned detector
(``convoy sim --detector oracle``) and steers the closed loop that renders convoy-view training
data. It reads :attr:`OracleDetector.truth`, which the lockstep harness sets before each frame; a
real agent never has this.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from convoy.sim.renderer import TargetTruth
from convoy.types import Box, Detection


class OracleDetector:
    """The true box with noise: ``miss_rate`` drops detections at random, ``noise`` jitters the box by
    that fraction of its size; the confidence grows with the robot's visible fraction."""

    name = "oracle"

    def __init__(self, seed: int, miss_rate: float = 0.1, noise: float = 0.03) -> None:
        self.truth: TargetTruth | None = None
        self.miss_rate = miss_rate
        self.noise = noise
        self._rng = np.random.default_rng(seed)

    def detect(self, image: Any, t: float) -> list[Detection]:
        tr = self.truth
        if tr is None or self._rng.random() < self.miss_rate:
            return []
        b = tr.box
        n = self._rng.normal(0.0, self.noise, 4)
        box = Box(b.cx + n[0] * b.w, b.cy + n[1] * b.h, max(1e-3, b.w * (1 + n[2])), max(1e-3, b.h * (1 + n[3])))
        return [Detection(box, float(min(1.0, max(0.0, 0.9 * tr.visible_fraction + 0.1))))]
