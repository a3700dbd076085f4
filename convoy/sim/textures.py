"""Procedural, tileable textures made once per renderer: sea-floor albedo, caustics, sensor noise.

All are periodic by construction (noise is shaped in the Fourier domain of the tile), so the
renderer samples them with wrap-around at any world coordinate without seams. Everything is drawn
from a seeded generator, so a seed fixes every texel.
"""

from __future__ import annotations

import math

import numpy as np

TILE = 512
TEXEL_M = 0.02
"""Sea-floor tile: 512 texels at 2 cm, a 10.24 m period."""


def fractal_noise(rng: np.random.Generator, size: int, beta: float, lo: float = 1.0) -> np.ndarray:
    """Tileable 1/f^beta noise on a size×size grid, normalised to zero mean and unit std.

    Frequencies (cycles per tile) below ``lo`` are removed.
    """
    f = np.fft.fftfreq(size) * size
    fr = np.sqrt(f[:, None] ** 2 + f[None, :] ** 2)
    amp = np.where(fr >= lo, 1.0 / np.maximum(fr, 1.0) ** beta, 0.0)
    spec = np.fft.fft2(rng.standard_normal((size, size))) * amp
    out = np.real(np.fft.ifft2(spec))
    out -= out.mean()
    return (out / (out.std() + 1e-12)).astype(np.float32)


def floor_texture(kind: str, rng: np.random.Generator) -> np.ndarray:
    """A TILE×TILE×3 float32 albedo (B, G, R) for ``seafloor`` (rippled sand with pebbles and weed)
    or ``reef`` (clumps of coral and rock in many hues over sand, with dark crevices)."""
    n = TILE
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32) / n
    large = fractal_noise(rng, n, 1.6, lo=1.0)
    mid = fractal_noise(rng, n, 1.2, lo=4.0)
    fine = fractal_noise(rng, n, 0.6, lo=16.0)
    sand = np.array([0.42, 0.52, 0.58], np.float32)  # pale sand (B, G, R)
    if kind == "reef":
        clumps = fractal_noise(rng, n, 1.4, lo=3.0)
        mask = np.clip((clumps + 0.2 * fine - 0.1) * 2.5, 0.0, 1.0)
        hue = fractal_noise(rng, n, 1.8, lo=2.0)
        palette = np.array(
            [[0.10, 0.22, 0.30], [0.16, 0.30, 0.22], [0.30, 0.22, 0.35], [0.08, 0.18, 0.40], [0.22, 0.28, 0.20]],
            np.float32,
        )
        idx = np.clip(((hue + 2.0) / 4.0 * len(palette)).astype(int), 0, len(palette) - 1)
        coral = palette[idx] * (0.75 + 0.25 * mid[..., None])
        crev = np.clip(0.55 + 0.45 * np.tanh(1.5 * fine + 0.8 * mid), 0.1, 1.0)[..., None]
        base = sand * (0.85 + 0.15 * large[..., None])
        tex = base * (1 - mask[..., None]) + coral * crev * mask[..., None]
    else:
        # ripples: a tileable wave with an integer number of periods, bent by the large noise
        phase = 2 * math.pi * (23 * xx + 7 * yy) + 2.5 * large
        ripple = 0.5 + 0.5 * np.sin(phase)
        shade = 0.80 + 0.12 * ripple + 0.06 * mid + 0.04 * fine
        pebbles = np.clip((fine - 2.2) * 2.0, 0.0, 1.0)
        weed = np.clip((mid + 0.5 * large - 1.7) * 1.5, 0.0, 1.0)
        tex = sand * shade[..., None]
        tex = tex * (1 - 0.6 * pebbles[..., None])
        tex = tex * (1 - weed[..., None]) + np.array([0.12, 0.26, 0.20], np.float32) * weed[..., None]
    return np.clip(tex, 0.0, 1.0).astype(np.float32)


def caustic_frames(rng: np.random.Generator, frames: int = 16, size: int = 256) -> np.ndarray:
    """``frames`` uint8 size×size caustic patterns looping in time (one loop = ``frames`` steps).

    C = clip(1 − |Σ_k sin(k·p + ω_k t)| / 2.5, 0, 1)^4 over six waves with integer wave numbers per
    tile (tileable) and integer temporal frequencies (periodic over the loop).
    """
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    waves = []
    for _ in range(6):
        kx, ky = rng.integers(-6, 7, 2)
        if kx == 0 and ky == 0:
            kx = 3
        waves.append((int(kx), int(ky), int(rng.integers(1, 3)) * rng.choice([-1, 1]), rng.uniform(0, 2 * math.pi)))
    out = np.empty((frames, size, size), np.uint8)
    for i in range(frames):
        s = np.zeros((size, size), np.float32)
        for kx, ky, w, ph in waves:
            s += np.sin(2 * math.pi * (kx * xx + ky * yy + w * i / frames) + ph)
        c = np.clip(1.0 - np.abs(s) / 2.5, 0.0, 1.0) ** 4
        out[i] = np.round(255 * c).astype(np.uint8)
    return out


def noise_bank(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Standard normal float32 noise, twice the frame in each direction, for random windows."""
    return rng.standard_normal((2 * height, 2 * width, 3), dtype=np.float32)
