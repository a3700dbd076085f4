"""Water currents: a constant vector plus an Ornstein–Uhlenbeck random part, scaled by depth.

The random part is spatially uniform (one process for the whole world) and is advanced with the
exact OU discretisation ``x ← μ + (x − μ)·e^(−Δt/τ) + σ·√(1 − e^(−2Δt/τ))·N(0, 1)``, started from
its stationary distribution, so its mean and variance are those configured at any step size.
"""

from __future__ import annotations

import math

import numpy as np

from convoy.sim.settings import CurrentSettings


class Current:
    """The current field of one world; :meth:`step` advances it, :meth:`velocity` samples it."""

    def __init__(self, settings: CurrentSettings, rng: np.random.Generator) -> None:
        self.settings = settings
        self._rng = rng
        self._mean = np.asarray(settings.velocity, float)
        self._sigma = np.asarray(settings.sigma, float)
        self._random = self._sigma * rng.standard_normal(3)
        self._depths = np.asarray(settings.profile_depths, float)
        self._factors = np.asarray(settings.profile_factors, float)

    def step(self, dt: float) -> None:
        """Advance the random part by ``dt`` seconds."""
        if dt <= 0:
            return
        a = math.exp(-dt / self.settings.tau_s)
        self._random = a * self._random + self._sigma * math.sqrt(1.0 - a * a) * self._rng.standard_normal(3)

    def factor(self, depth: float) -> float:
        """The depth-profile factor at ``depth`` metres (1 with no profile)."""
        if self._depths.size == 0:
            return 1.0
        return float(np.interp(depth, self._depths, self._factors))

    def velocity(self, depth: float) -> np.ndarray:
        """The water velocity (world x, y, z; m/s) at ``depth`` metres now."""
        return (self._mean + self._random) * self.factor(depth)
