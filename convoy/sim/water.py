"""Water optics per Jerlov type: attenuation, backscatter, veiling light and ambient light by depth.

Inherent optical properties are Solonenko & Mobley (2015) at 450/500/550/600/650 nm (absorption
``a``, scattering ``b``, diffuse attenuation ``K_d``), folded into the camera's three broad channels
with sensitivity weights. The image model is the revised one of Akkaynak & Treibitz (2018)::

    I_c = J_c · e^(−β^D_c z) + B^∞_c · (1 − e^(−β^B_c z)),     J_c = ρ_c · E_c(d) · shading

with z the range along the ray, d the vertical depth, ``E_c(d) = e^(−K_d,c d)`` (surface irradiance
1), the wideband direct attenuation β^D = a + 0.3·b (the effective coefficient of forward-peaked
scattering, STSR), the backscatter coefficient β^B = c = a + b, and the veiling light
``B^∞_c = (b_c / c_c) · E_c(d)``. All arrays here are in OpenCV channel order, **B, G, R**.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from convoy.sim.settings import WATER_TYPES

MAX_VISIBILITY_M = 60.0
"""Visibility is capped here (the clearest oceanic water sees about this far in practice)."""

# Solonenko & Mobley 2015 (5C at 600/650 nm: Williamson & Hollins 2022 interpolation)
# fmt: off
_IOP = {
    "I": ((0.018, 0.026, 0.062, 0.228, 0.334), (0.004, 0.002, 0.002, 0.001, 0.001), (0.022, 0.029, 0.065, 0.233, 0.341)),
    "IA": ((0.022, 0.028, 0.062, 0.228, 0.334), (0.006, 0.005, 0.004, 0.003, 0.002), (0.026, 0.032, 0.066, 0.234, 0.342)),
    "IB": ((0.024, 0.029, 0.062, 0.228, 0.334), (0.068, 0.06, 0.054, 0.049, 0.045), (0.034, 0.039, 0.073, 0.241, 0.349)),
    "II": ((0.024, 0.029, 0.062, 0.228, 0.334), (0.504, 0.421, 0.358, 0.309, 0.27), (0.062, 0.064, 0.1, 0.27, 0.375)),
    "III": ((0.039, 0.036, 0.065, 0.229, 0.336), (1.38, 1.15, 0.98, 0.845, 0.737), (0.124, 0.109, 0.144, 0.324, 0.426)),
    "1C": ((0.105, 0.064, 0.076, 0.236, 0.344), (0.514, 0.429, 0.365, 0.314, 0.274), (0.179, 0.12, 0.129, 0.317, 0.439)),
    "3C": ((0.154, 0.081, 0.082, 0.239, 0.346), (1.5, 1.25, 1.06, 0.916, 0.8), (0.319, 0.197, 0.187, 0.38, 0.498)),
    "5C": ((0.297, 0.151, 0.117, 0.259, 0.367), (1.87, 1.56, 1.33, 1.15, 1.0), (0.535, 0.319, 0.255, 0.45, 0.56)),
    "7C": ((0.542, 0.29, 0.195, 0.301, 0.403), (3.3, 2.76, 2.35, 2.03, 1.77), (0.924, 0.56, 0.409, 0.527, 0.635)),
    "9C": ((0.943, 0.543, 0.348, 0.39, 0.456), (4.39, 3.67, 3.12, 2.69, 2.35), (1.56, 1.0, 0.696, 0.72, 0.775)),
}
# fmt: on
# K_d of 5C at 600/650 nm is missing in the source; the values above extrapolate 3C→7C.

# camera channel sensitivities over the five bands (rows B, G, R), broad as real Bayer filters are
_SENSITIVITY = np.array(
    [[0.60, 0.35, 0.05, 0.00, 0.00], [0.05, 0.30, 0.50, 0.15, 0.00], [0.00, 0.00, 0.10, 0.55, 0.35]]
)
_SENSITIVITY /= _SENSITIVITY.sum(axis=1, keepdims=True)

_SERIES = (("I", "IA", "IB", "II", "III"), ("1C", "3C", "5C", "7C", "9C"))
"""Jerlov's oceanic and coastal series, clearest first: :meth:`Water.continuum` draws between neighbours."""


@dataclass(frozen=True)
class Water:
    """Wideband optical coefficients of one water body, per channel in B, G, R order (1/m).

    ``beta_d`` direct attenuation, ``beta_b`` backscatter coefficient, ``albedo`` = b/c (veiling
    light per unit ambient light), ``kd`` diffuse attenuation of daylight with depth.
    """

    name: str
    beta_d: np.ndarray
    beta_b: np.ndarray
    albedo: np.ndarray
    kd: np.ndarray

    @classmethod
    def of_type(cls, name: str, turbidity: float = 1.0) -> Water:
        """The water of Jerlov type ``name``, with its scattering scaled by ``turbidity``."""
        return cls.between(name, name, 0.0, turbidity)

    @classmethod
    def between(cls, first: str, second: str, t: float, turbidity: float = 1.0) -> Water:
        """The water ``t`` of the way from Jerlov type ``first`` to ``second`` (the inherent optical
        properties interpolated in log space; ``t`` may lie a little outside [0, 1] to go beyond
        either type), with its scattering scaled by ``turbidity``."""
        for name in (first, second):
            if name not in _IOP:
                raise ValueError(f"water type must be one of {', '.join(WATER_TYPES)}, got {name!r}")
        if not turbidity > 0:
            raise ValueError(f"turbidity must be > 0, got {turbidity}")
        if not -1.0 <= t <= 2.0:
            raise ValueError(f"t must be in [-1, 2], got {t}")
        if first == second or t == 0.0:
            a, b0, kd = (np.asarray(v, float) for v in _IOP[first])
        else:
            a, b0, kd = (
                np.exp((1.0 - t) * np.log(u) + t * np.log(v)) for u, v in zip(_IOP[first], _IOP[second], strict=True)
            )
        b = b0 * turbidity
        kd = np.maximum(kd + 0.05 * (turbidity - 1.0) * b0, 0.5 * kd)  # more particles, faster fall-off of daylight
        c = a + b
        s = _SENSITIVITY
        name = first if first == second or t == 0.0 else f"{first}~{second}@{t:.2f}"
        return cls(name=name, beta_d=s @ (a + 0.3 * b), beta_b=s @ c, albedo=s @ (b / c), kd=s @ kd)

    @classmethod
    def random(cls, rng: np.random.Generator, types: tuple[str, ...] | None = None) -> Water:
        """A randomised water body for datasets (notes §1): a type weighted toward IB–3C, turbidity
        × U[0.6, 1.4], β^D = β^D × U[0.8, 1.3] (kept ≤ β^B)."""
        names = types or WATER_TYPES
        weights = np.array([{"IB": 3, "II": 3, "III": 2, "1C": 3, "3C": 2}.get(n, 1) for n in names], float)
        name = names[int(rng.choice(len(names), p=weights / weights.sum()))]
        return cls.of_type(name, turbidity=float(rng.uniform(0.6, 1.4)))._jittered(rng)

    @classmethod
    def continuum(cls, rng: np.random.Generator, avoid: tuple[str, ...] = (), factor: float = 1.25) -> Water:
        """A water body drawn from the continuum along the Jerlov series rather than from its ten
        types: a segment between neighbouring types of the oceanic (I … III) or coastal (1C … 9C)
        series, a point on it (U[0, 1], the last segment of each series reaching 30% beyond its
        end), turbidity × U[0.5, 1.6] and the jitter of :meth:`random`.

        A draw whose β^D and β^B are both within ``factor`` of those of a type in ``avoid`` in every
        channel is drawn again, so that waters kept for testing stay unseen (at most 1000 draws)."""
        refs = [cls.of_type(name) for name in avoid]
        lim = math.log(factor)
        for _ in range(1000):
            series = _SERIES[int(rng.integers(len(_SERIES)))]
            i = int(rng.integers(len(series) - 1))
            t = float(rng.uniform(0.0, 1.3 if i == len(series) - 2 else 1.0))
            w = cls.between(series[i], series[i + 1], t, turbidity=float(rng.uniform(0.5, 1.6)))._jittered(rng)
            if not any(w._within(ref, lim) for ref in refs):
                return w
        raise ValueError(f"no water outside a factor {factor} of {', '.join(avoid)} in 1000 draws")

    def _jittered(self, rng: np.random.Generator) -> Water:
        beta_d = np.minimum(self.beta_d * rng.uniform(0.8, 1.3, 3), self.beta_b)
        return Water(self.name, beta_d, self.beta_b, self.albedo, self.kd)

    def _within(self, other: Water, log_factor: float) -> bool:
        """Both coefficients within ``exp(log_factor)`` of ``other``'s in every channel."""
        return all(
            float(np.max(np.abs(np.log(u / v)))) < log_factor
            for u, v in ((self.beta_d, other.beta_d), (self.beta_b, other.beta_b))
        )

    def ambient(self, depth: float) -> np.ndarray:
        """Daylight irradiance reaching ``depth`` metres, per channel (surface = 1)."""
        return np.exp(-self.kd * max(depth, 0.0))

    def veiling(self, depth: float) -> np.ndarray:
        """Veiling light B^∞ at ``depth``: what open water looks like there, per channel."""
        return self.albedo * self.ambient(depth)

    def transmission(self, range_m: float | np.ndarray) -> np.ndarray:
        """Direct transmission e^(−β^D z) per channel for range(s) z (shape (..., 3))."""
        return np.exp(-np.multiply.outer(np.asarray(range_m, float), self.beta_d))

    def visibility_m(self, contrast: float = 0.02) -> float:
        """Range at which an object's contrast falls to ``contrast`` in the clearest channel."""
        return min(MAX_VISIBILITY_M, math.log(1.0 / contrast) / float(np.min(0.5 * (self.beta_d + self.beta_b))))
