"""The Aqua hexapod as the renderer draws it: a rounded slab shell, six hip pods and six flippers.

Dimensions follow Aqua (≈ 0.65 × 0.45 × 0.13 m shell, six ≈ 0.2 m paddle flippers on hip pods along
the sides), scaled by ``BodySettings.scale``. The flippers beat in an alternating tripod gait,
``θ_i(t) = θ₀ + A·sin(2π f t + φ_i)`` about each hip's lateral axis (θ = 0 points straight back,
positive down), so the silhouette changes at the gait frequency. Appearance variants follow the
SUIM photograph (red shell, white rim, black hip pods, pale flippers) and other Aqua shells
(yellow, grey), and a yellow shell with a sensor pack on top.

A model is a list of *parts*; each part is convex (its faces never overlap each other once back
faces are culled), so the renderer only has to order parts, not faces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

LENGTH_M, WIDTH_M, HEIGHT_M = 0.65, 0.45, 0.13
FLIPPER_LENGTH_M, FLIPPER_ROOT_W, FLIPPER_TIP_W = 0.20, 0.05, 0.09
HIP_X = (0.25, 0.0, -0.25)
FLIPPER_MEAN_DEG = 25.0

# albedo per part in B, G, R (linear reflectance)
_COLOURS = {
    "aqua-red": {
        "top": (0.10, 0.08, 0.50),
        "side": (0.72, 0.72, 0.70),
        "bottom": (0.30, 0.30, 0.30),
        "flipper": (0.60, 0.62, 0.58),
    },
    "aqua-yellow": {
        "top": (0.04, 0.50, 0.72),
        "side": (0.04, 0.42, 0.62),
        "bottom": (0.22, 0.22, 0.22),
        "flipper": (0.05, 0.05, 0.06),
    },
    "aqua-grey": {
        "top": (0.50, 0.50, 0.47),
        "side": (0.42, 0.42, 0.40),
        "bottom": (0.20, 0.20, 0.20),
        "flipper": (0.05, 0.05, 0.06),
    },
}
_COLOURS["aqua-sensor-pack"] = _COLOURS["aqua-yellow"]  # the yellow shell; the pack on top is geometry
_POD = (0.04, 0.04, 0.045)
_PLATE = (0.03, 0.03, 0.035)
_PACK = (0.12, 0.12, 0.13)
_PACK_CAP = (0.05, 0.30, 0.80)


@dataclass(frozen=True)
class Part:
    """One convex piece: ``faces`` index into the model's vertex array; ``normals`` (outward, body
    frame) and ``albedo`` (B, G, R) per face; ``decal`` parts lie on the shell's top and are drawn
    right after it."""

    name: str
    faces: tuple[np.ndarray, ...]
    normals: np.ndarray
    albedo: np.ndarray
    decal: bool = False


def _rounded_rect(length: float, width: float, radius: float, per_corner: int = 4) -> np.ndarray:
    pts = []
    hx, hy = length / 2 - radius, width / 2 - radius
    for cx, cy, a0 in ((hx, hy, 0.0), (-hx, hy, 90.0), (-hx, -hy, 180.0), (hx, -hy, 270.0)):
        for k in range(per_corner + 1):
            a = math.radians(a0 + 90.0 * k / per_corner)
            pts.append((cx + radius * math.cos(a), cy + radius * math.sin(a)))
    return np.array(pts)


def _prism(outline: np.ndarray, z0: float, z1: float, top: tuple, side: tuple, bottom: tuple, base: int):
    """Vertices and faces of a vertical prism over a convex CCW outline (x, y)."""
    n = len(outline)
    verts = np.concatenate([np.c_[outline, np.full(n, z1)], np.c_[outline, np.full(n, z0)]])
    faces, normals, albedo = [np.arange(n) + base], [(0.0, 0.0, 1.0)], [top]
    faces.append(np.arange(n)[::-1] + n + base)
    normals.append((0.0, 0.0, -1.0))
    albedo.append(bottom)
    for i in range(n):
        j = (i + 1) % n
        faces.append(np.array([i, i + n, j + n, j]) + base)
        e = outline[j] - outline[i]
        nrm = np.array([e[1], -e[0], 0.0])
        normals.append(tuple(nrm / np.linalg.norm(nrm)))
        albedo.append(side)
    return verts, faces, np.array(normals), np.array(albedo, float)


def _box(cx: float, cy: float, cz: float, lx: float, ly: float, lz: float, colour: tuple, base: int):
    outline = np.array(
        [(cx + lx / 2, cy - ly / 2), (cx + lx / 2, cy + ly / 2), (cx - lx / 2, cy + ly / 2), (cx - lx / 2, cy - ly / 2)]
    )
    return _prism(outline, cz - lz / 2, cz + lz / 2, colour, colour, colour, base)


class RobotModel:
    """Static geometry of one appearance at one scale; :meth:`posed` adds the flippers at time ``t``."""

    def __init__(self, appearance: str = "aqua-yellow", scale: float = 1.0) -> None:
        if appearance not in _COLOURS:
            raise ValueError(f"appearance must be one of {', '.join(_COLOURS)}, got {appearance!r}")
        self.appearance, self.scale = appearance, scale
        col = _COLOURS[appearance]
        verts: list[np.ndarray] = []
        parts: list[Part] = []
        base = 0

        def add(name: str, geo, **kw) -> None:
            nonlocal base
            v, f, nrm, alb = geo
            verts.append(v)
            parts.append(Part(name, tuple(f), nrm, alb, **kw))
            base += len(v)

        h = HEIGHT_M / 2
        add("shell", _prism(_rounded_rect(LENGTH_M, WIDTH_M, 0.1), -h, h, col["top"], col["side"], col["bottom"], base))
        # black face plate over the front cameras, a thin decal on the shell's top
        plate = np.array([(0.30, -0.10), (0.30, 0.10), (0.22, 0.12), (0.22, -0.12)])
        add("plate", _prism(plate, h, h + 0.004, _PLATE, _PLATE, _PLATE, base), decal=True)
        for x in HIP_X:
            for side in (1.0, -1.0):
                add(f"pod{x:+.2f}{side:+.0f}", _box(x, side * (WIDTH_M / 2 + 0.02), 0.0, 0.07, 0.05, 0.08, _POD, base))
        if appearance == "aqua-sensor-pack":
            add("pack", _box(-0.06, 0.0, h + 0.045, 0.28, 0.16, 0.09, _PACK, base))
            add("pack-cap", _box(0.04, 0.0, h + 0.11, 0.07, 0.07, 0.04, _PACK_CAP, base))
        self.vertices = np.concatenate(verts) * scale
        self.parts = tuple(parts)
        # flattened face tables over all static parts (the renderer's fast path)
        self.face_vertices: tuple[np.ndarray, ...] = tuple(f for p in parts for f in p.faces)
        self.face_part = np.array([i for i, p in enumerate(parts) for _ in p.faces])
        self.face_normal = np.concatenate([p.normals for p in parts])
        self.face_albedo = np.concatenate([p.albedo for p in parts])
        self.face_centroid = np.array([self.vertices[f].mean(axis=0) for f in self.face_vertices])
        self.part_decal = np.array([p.decal for p in parts])
        self.flipper_albedo = np.array(col["flipper"], float)
        # every face drawn, the six flipper plates last (one part each, vertices after the static
        # ones): flat tables so the renderer culls, shades and projects them with array operations
        nv, nparts = len(self.vertices), len(parts)
        self.all_faces: tuple[np.ndarray, ...] = self.face_vertices + tuple(np.arange(4) + nv + 4 * k for k in range(6))
        self.all_part = np.concatenate([self.face_part, nparts + np.arange(6)])
        self.all_albedo = np.concatenate([self.face_albedo, np.repeat(self.flipper_albedo[None], 6, axis=0)])
        self.all_two_sided = np.zeros(len(self.all_part), bool)
        self.all_two_sided[-6:] = True
        self.face_sizes = np.array([len(f) for f in self.all_faces])
        self.face_starts = np.concatenate([[0], np.cumsum(self.face_sizes)[:-1]])
        self.flat_vertices = np.concatenate(self.all_faces)
        self.flat_face = np.repeat(np.arange(len(self.all_faces)), self.face_sizes)
        self.hips = np.array([(x, side * (WIDTH_M / 2 + 0.045), 0.0) for x in HIP_X for side in (1.0, -1.0)]) * scale
        # alternating tripod: front-left, middle-right, rear-left together
        self.phases = np.array([0.0, math.pi, math.pi, 0.0, 0.0, math.pi])
        out = np.sign(self.hips[:, 1])[:, None] * np.array([0.0, 1.0, 0.0])  # outward from the hull
        self._flipper_offsets = (
            out * FLIPPER_ROOT_W * scale / 2,
            out * (FLIPPER_TIP_W * scale / 2 + 0.02 * scale),
            out * FLIPPER_TIP_W * scale / 2,
        )

    def flipper_angles(self, t: float, gait_hz: float, amplitude_deg: float, phase: float = 0.0) -> np.ndarray:
        """The six hip angles θ_i(t) in radians (0 = straight back, positive down)."""
        return np.radians(FLIPPER_MEAN_DEG) + np.radians(amplitude_deg) * np.sin(
            2 * math.pi * gait_hz * t + self.phases + phase
        )

    def flippers(
        self, t: float, gait_hz: float, amplitude_deg: float, phase: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Flipper corner vertices (6, 4, 3) and plate normals (6, 3) in the body frame at time ``t``."""
        th = self.flipper_angles(t, gait_hz, amplitude_deg, phase)
        d = np.zeros((6, 3))  # along the flipper
        np.negative(np.cos(th), out=d[:, 0])
        np.negative(np.sin(th), out=d[:, 2])
        root = self.hips
        tip = root + FLIPPER_LENGTH_M * self.scale * d
        quad = np.empty((6, 4, 3))
        root_off, tip_out, tip_in = self._flipper_offsets
        np.subtract(root, root_off, out=quad[:, 0])
        np.add(root, root_off, out=quad[:, 1])
        np.add(tip, tip_out, out=quad[:, 2])
        np.subtract(tip, tip_in, out=quad[:, 3])
        # d × (0, 1, 0), written out as np.cross evaluates it
        normal = np.empty((6, 3))
        np.subtract(0.0, d[:, 2], out=normal[:, 0])
        np.subtract(d[:, 2] * 0.0, d[:, 0] * 0.0, out=normal[:, 1])
        normal[:, 2] = d[:, 0]
        return quad, normal

    def extent(self, t: float = 0.0, gait_hz: float = 2.5, amplitude_deg: float = 25.0) -> np.ndarray:
        """All points of the posed model (body frame), for bounds and tests."""
        quad, _ = self.flippers(t, gait_hz, amplitude_deg)
        return np.concatenate([self.vertices, quad.reshape(-1, 3)])


@lru_cache(maxsize=32)
def model(appearance: str, scale: float) -> RobotModel:
    """The shared model for an appearance and scale (models are immutable once built)."""
    return RobotModel(appearance, scale)
