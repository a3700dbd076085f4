"""Underwater camera images of Aqua robots, with ground truth, in pure numpy/OpenCV (≈ 4 ms a frame).

Usable without a :class:`convoy.sim.world.World` (datasets call it directly)::

    from convoy.sim.renderer import Renderer, Target
    from convoy.sim.geometry import CameraPose, Pose
    from convoy.sim.water import Water

    r = Renderer(CameraSettings(), Water.of_type("II"), background="reef", floor_depth=12.0, seed=3)
    cam = CameraPose.looking([0, 0, -6], yaw=0.0, pitch=-0.1)
    shot = r.render(cam, [Target("aqua-1", Pose(x=2.0, z=-6.2, yaw=0.5), BodySettings())], t=1.3, rng=rng)
    shot.image            # H×W×3 uint8 BGR (after JPEG when effects.jpeg), shot.jpeg its bytes
    shot.truth["aqua-1"]  # TargetTruth(box, visible_fraction, range_m, contrast), absent if unseen
    shot.labels           # H×W uint8: 0 = water/floor, i + 1 = targets[i] where it is visible

    r.render(cam, [], t, rng)                 # a robot-free background through the same water
    fg = r.foreground(cam, targets, t, rng)   # the robots alone: fg.image (linear, with water along
                                              # the line of sight) and fg.alpha, to paste over
    Renderer.composite(background_image, fg)  # … any robot-free background (uint8 BGR)

Pipeline per frame (notes/underwater.md §1), all float32:

1. Scene radiance J and range z. The background is analytic: each pixel's ray hits the sea-floor
   plane (a tileable albedo texture, lit by daylight at the floor's depth, with animated caustics
   that fade as ``e^(−K_d d)``), the surface (Snell's window, 48.6°) or nothing (open water). Rays
   are computed on a quarter-resolution grid and upsampled, since z and the texture coordinates are
   smooth. Robots are convex parts filled with ``cv2.fillConvexPoly`` (sub-pixel vertices), back
   faces culled, parts ordered far to near, Lambertian-shaded under light from above; the same
   fills write the per-pixel range and a label image.
2. Water: ``I = J·e^(−β^D z)`` blurred by forward scatter (blend with a Gaussian blur weighted by
   range), plus backscatter ``B^∞(1 − e^(−β^B z))``, the veiling light brighter toward the surface.
3. Marine snow: particles fixed in world cells (hashed from the seed, sinking slowly), so they are
   coherent from frame to frame; small bright dots and larger out-of-focus blobs.
4. Camera: motion blur along the image motion of the camera's own rotation, vignetting,
   auto-exposure and partial white balance, Poisson–Gaussian noise, gamma 2, JPEG.

Speed without changing the image: every full-frame step is one OpenCV/numpy pass writing in place;
the texture lookups run only on image rows the floor can reach, attenuation and forward scatter
only on rows with signal (plus the blur's reach); texture coordinates wrap in the integer part of
the fixed-point maps; exponents are floored at −60 (subnormal floats slow every later pass); the
robot's faces are projected, culled and shaded as arrays, and only ``fillConvexPoly`` runs per face;
marine-snow particles are cached per block of world cells. Frames match the straightforward
formulation to a grey level on a few pixels (``tests/sim`` checks the skipped rows and the cache).

Ground truth for each target: the box of its projection (near-clipped, then clipped to the image),
the fraction of its silhouette that is in the image and not hidden by a nearer robot, the range
from the camera, and its contrast against the water. A target is left out when nothing of it is
visible or when a camera could not tell it from the water: its own contrast (Weber's, over its
visible pixels, in the channel where it is largest, as :func:`convoy.sim.contrast.contrast_at_range`
measures it) is below ``visibility_contrast``. The contrast is the scene's: the robot's radiance
attenuated over each pixel's range against the veiling light it hides, before forward scatter,
marine snow and the sensor. Robots are drawn up to 1 m beyond the water's visibility range for a
contrast-1 object (:meth:`Water.visibility_m`); a robot brighter than the water can stand out a
little beyond it, a dark one fades before it. With backscatter or attenuation turned off the
contrast is not defined and the range rule stands in (visible up to ``visibility_m``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from convoy.sim import textures
from convoy.sim.geometry import CameraPose, Pose
from convoy.sim.robot_model import model
from convoy.sim.settings import BACKGROUNDS, BodySettings, CameraSettings, EffectSettings
from convoy.sim.water import Water
from convoy.types import Box

FAR_M = 300.0
NEAR_M = 0.05
SNELL_COS = math.cos(math.radians(48.6))
_LOW = 4  # background rays are traced on a grid this many times coarser


@dataclass(frozen=True, slots=True)
class TargetTruth:
    """Ground truth of one robot in one image: the normalised box of its projection clipped to the
    image, the fraction of its silhouette actually visible (in the image and unoccluded), the
    range from the camera's optical centre to the robot's centre, m, and its Weber contrast against
    the water (best channel; ``inf`` where the effects leave it undefined)."""

    box: Box
    visible_fraction: float
    range_m: float
    contrast: float


@dataclass(frozen=True)
class Target:
    """A robot to draw: its id, pose, body (appearance, scale, gait) and a gait phase offset."""

    id: str
    pose: Pose
    body: BodySettings = field(default_factory=BodySettings)
    gait_phase: float = 0.0


@dataclass(frozen=True)
class Rendered:
    """One rendered frame: the image (uint8 BGR), its JPEG bytes (``None`` without the JPEG effect),
    the ground truth by target id, the label image and the per-pixel range (m, float32)."""

    image: np.ndarray
    jpeg: bytes | None
    truth: dict[str, TargetTruth]
    labels: np.ndarray
    range_m: np.ndarray


@dataclass(frozen=True)
class Foreground:
    """Robots alone: ``image`` linear radiance through the water (H×W×3 float32, exposure applied)
    and ``alpha`` (H×W float32, 1 on robot pixels), with the truth; see :meth:`Renderer.composite`."""

    image: np.ndarray
    alpha: np.ndarray
    truth: dict[str, TargetTruth]


SURFACE_CLEARANCE_M = 0.01
"""How far below the surface a camera at or above it is rendered from (see :func:`submerged`)."""


def submerged(cam: CameraPose) -> CameraPose:
    """``cam``, moved down to :data:`SURFACE_CLEARANCE_M` below the surface if it is not already
    deeper: above it every ray up would meet the surface behind the camera (a negative range)."""
    if float(cam.position[2]) <= -SURFACE_CLEARANCE_M:
        return cam
    pos = np.array(cam.position, float)
    pos[2] = -SURFACE_CLEARANCE_M
    return replace(cam, position=pos)


def encode_jpeg(image: np.ndarray, quality: int = 85) -> bytes:
    """JPEG bytes of an H×W×3 uint8 BGR image (OpenCV)."""
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError(f"JPEG encoding failed for an image of shape {image.shape}")
    return buf.tobytes()


def decode_jpeg(data: bytes) -> np.ndarray:
    """The H×W×3 uint8 BGR image of JPEG bytes; ValueError if they are not a decodable image."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"not a decodable JPEG image ({len(data)} bytes)")
    return img


def _hash_uniform4(cells: np.ndarray, salt: int) -> np.ndarray:
    """Four deterministic uniforms in [0, 1) per integer cell (N, 3) and salt: (N, 4), 16 bits each."""
    h = _hash(cells, salt)
    shifts = np.array([0, 16, 32, 48], np.uint64)
    return ((h[:, None] >> shifts) & np.uint64(0xFFFF)).astype(np.float32) * np.float32(1.0 / 65536.0)


def _hash(cells: np.ndarray, salt: int) -> np.ndarray:
    """splitmix64-style hash of integer cell coordinates (N, 3) and a salt, as uint64."""
    with np.errstate(over="ignore"):
        h = (cells[:, 0].astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)) ^ (
            cells[:, 1].astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)
        )
        h ^= cells[:, 2].astype(np.uint64) * np.uint64(0x165667B19E3779F9)
        h ^= np.uint64(salt & 0xFFFFFFFFFFFFFFFF)
        h ^= h >> np.uint64(30)
        h *= np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(27)
        h *= np.uint64(0x94D049BB133111EB)
        h ^= h >> np.uint64(31)
    return h


@dataclass(frozen=True, slots=True)
class _Faces:
    """The visible faces of one drawn robot, in part order: vertices in 1/16-pixel fixed point
    (for ``fillConvexPoly``), colours and ranges; :meth:`polys` gives them in pixels."""

    pts: list[np.ndarray]
    colours: np.ndarray
    ranges: np.ndarray
    px: np.ndarray  # projected vertices, pixels
    vertices: list[np.ndarray]  # index arrays into px per face
    clipped: dict[int, np.ndarray]  # polygons of faces clipped at the near plane, by position

    def polys(self, i0: int, i1: int) -> list[np.ndarray]:
        return [self.clipped[i] if i in self.clipped else self.px[self.vertices[i]] for i in range(i0, i1)]


class Renderer:
    """Renders one camera's view through one water body over one kind of background.

    ``floor_depth`` is the sea floor's depth (ignored for ``open`` and ``surface`` backgrounds);
    ``seed`` fixes textures and marine snow. Per-frame randomness (noise) comes from the ``rng``
    passed to :meth:`render`, so a caller that seeds it per frame gets byte-identical frames.
    Internally images are planar float32 (3, H, W) in B, G, R order; outputs are OpenCV's H×W×3.
    """

    def __init__(
        self,
        camera: CameraSettings,
        water: Water,
        *,
        background: str = "seafloor",
        effects: EffectSettings | None = None,
        floor_depth: float = 11.0,
        seed: int = 0,
        visibility_contrast: float = 0.02,
    ) -> None:
        if background not in BACKGROUNDS:
            raise ValueError(f"background must be one of {', '.join(BACKGROUNDS)}, got {background!r}")
        self.camera, self.water, self.background = camera, water, background
        self.effects = effects or EffectSettings()
        self.floor_depth = floor_depth
        self.seed = seed
        self.visibility_m = water.visibility_m(visibility_contrast)
        self.visibility_contrast = visibility_contrast
        w, h = camera.width, camera.height
        self.f = camera.focal_px
        self.cx, self.cy = (w - 1) / 2.0, (h - 1) / 2.0
        rng = np.random.default_rng([seed, 7])
        self._floor = background in ("seafloor", "reef")
        if self._floor:
            tex = textures.floor_texture(background, rng)
            # split into a low-frequency colour tile (sampled on the coarse grid) and a luminance
            # detail ratio (sampled per pixel), which is what makes the floor cheap
            n = textures.TILE
            small = cv2.resize(tex, (n // 8, n // 8), interpolation=cv2.INTER_AREA)
            self._colour = np.pad(small, ((1, 1), (1, 1), (0, 0)), mode="wrap")
            lum = tex.mean(axis=2)
            smooth = cv2.resize(cv2.resize(lum, (n // 8, n // 8), interpolation=cv2.INTER_AREA), (n, n))
            self._detail = np.clip(lum / np.maximum(smooth, 1e-3) * 128.0, 0, 255).astype(np.uint8)
            far = cv2.GaussianBlur(np.pad(self._detail, 16, mode="wrap"), (0, 0), 2.0)[16:-16, 16:-16]
            self._detail_far = np.ascontiguousarray(far)
        self._caustics = textures.caustic_frames(rng)
        self._noise = textures.noise_bank(rng, h, w).transpose(2, 0, 1).copy()  # planar (3, 2H, 2W)
        lw, lh = math.ceil(w / _LOW) + 1, math.ceil(h / _LOW) + 1
        u = np.arange(lw) * (w - 1) / (lw - 1)
        v = np.arange(lh) * (h - 1) / (lh - 1)
        uu, vv = np.meshgrid(u, v)
        rays = np.stack([(uu - self.cx) / self.f, (vv - self.cy) / self.f, np.ones_like(uu)], axis=-1)
        self._rays_lo = (rays / np.linalg.norm(rays, axis=-1, keepdims=True)).reshape(-1, 3)
        self._lo_shape = (lh, lw)
        self._row_source = np.floor((np.arange(h) + 0.5) * (lh / h) - 0.5).astype(np.int64)
        fu, fv = np.meshgrid((np.arange(w) - self.cx) / self.f, (np.arange(h) - self.cy) / self.f)
        cos4 = 1.0 / (1.0 + fu**2 + fv**2) ** 2
        self._vignette = (1.0 - self.effects.vignetting * (1.0 - cos4)).astype(np.float32)
        self._vignette_128 = self._vignette / np.float32(128.0)
        self._vignette_lo = cv2.resize(self._vignette, (lw, lh), interpolation=cv2.INTER_AREA).reshape(-1)
        self._blur_kernels: dict[tuple[int, int], np.ndarray] = {}
        self._snow_cells: tuple | None = None  # (cell block, particle positions, sizes) last used

    # -- public ------------------------------------------------------------------------------------

    def render(self, cam: CameraPose, targets: Sequence[Target], t: float, rng: np.random.Generator) -> Rendered:
        """The camera's image of ``targets`` at time ``t`` (s; drives flippers, caustics, snow).

        A camera at or above the surface (a body at the surface pitched up lifts its camera out) is
        rendered from just below it, :data:`SURFACE_CLEARANCE_M`: this renderer has no air."""
        cam = submerged(cam)
        radiance, rng_map, veil, labels, truth, gain, rows = self._scene(cam, targets, t)
        img = self._water(radiance, rng_map, veil, cam, gain, t, rows=rows)
        img8 = self._sensor(img, cam, rng)
        jpeg = None
        if self.effects.jpeg:
            jpeg = encode_jpeg(img8, self.camera.jpeg_quality)
            img8 = decode_jpeg(jpeg)
        return Rendered(img8, jpeg, truth, labels, rng_map)

    def foreground(self, cam: CameraPose, targets: Sequence[Target], t: float, rng: np.random.Generator) -> Foreground:
        """The robots alone through the water (direct signal + backscatter in front of them), with
        an alpha mask, to paste over any robot-free background with :meth:`composite`."""
        cam = submerged(cam)
        radiance, rng_map, _, labels, truth, gain, rows = self._scene(cam, targets, t, background=False)
        img = self._water(radiance, rng_map, None, cam, gain, t, snow=False, rows=rows)
        alpha = cv2.GaussianBlur((labels > 0).astype(np.float32), (3, 3), 0.6)
        img = np.ascontiguousarray(img.transpose(1, 2, 0)) * alpha[..., None]
        return Foreground(img, alpha, truth)

    def composite(self, background: np.ndarray, fg: Foreground, rng: np.random.Generator | None = None) -> np.ndarray:
        """Paste a :class:`Foreground` over a uint8 BGR background (same size); returns uint8 BGR.

        The foreground goes through the same camera model (gamma; noise when ``rng`` is given)."""
        x = np.clip(fg.image, 0.0, 1.0)
        if rng is not None and self.effects.noise:
            x = self._noisy(x.transpose(2, 0, 1).copy(), rng).transpose(1, 2, 0)
        fg8 = np.sqrt(np.clip(x, 0.0, 1.0)) * 255.0
        a = fg.alpha[..., None]
        out = background.astype(np.float32) * (1.0 - a) + fg8 * a
        return cv2.convertScaleAbs(out)

    # -- scene ---------------------------------------------------------------------------------------

    def _gain(self, depth: float) -> np.ndarray:
        """Exposure × white-balance gain per channel for a camera at ``depth``."""
        e = self.water.ambient(depth)
        wb = (e.max() / e) ** self.effects.white_balance
        veil = self.water.veiling(depth) * wb
        g = self.effects.exposure / max(float(veil.max()), 1e-4)
        # in very clear water the veil is dark: cap the gain so a white surface lit at this depth
        # stays below clipping, as a camera's auto-exposure metering the whole scene would
        g = min(g, 0.75 / max(float((e * wb).max()), 1e-4))
        return (g * wb).astype(np.float32)

    def _scene(self, cam: CameraPose, targets: Sequence[Target], t: float, background: bool = True):
        """Radiance, range, veil factor, labels, truth, gain, and the rows [y0, y1) outside which
        the radiance is zero (what the water's direct-signal passes may skip)."""
        h, w = self.camera.height, self.camera.width
        gain = self._gain(cam.depth)
        if background:
            radiance, rng_map, veil, bg_rows = self._background(cam, t, gain)
        else:
            radiance = np.zeros((3, h, w), np.float32)
            rng_map = np.full((h, w), FAR_M, np.float32)
            veil, bg_rows = None, (0, 0)
        labels = np.zeros((h, w), np.uint8)
        truth, robot_rows = self._draw_robots(cam, targets, t, gain, radiance, rng_map, labels)
        spans = [r for r in (bg_rows, robot_rows) if r[1] > r[0]]
        rows = (min(r[0] for r in spans), max(r[1] for r in spans)) if spans else (0, 0)
        return radiance, rng_map, veil, labels, truth, gain, rows

    def _background(self, cam: CameraPose, t: float, gain: np.ndarray):
        """Planar radiance (3, H, W), range (H, W) and veiling-light factor (H, W) without robots."""
        h, w = self.camera.height, self.camera.width
        lh, lw = self._lo_shape
        d = self._rays_lo @ cam.rotation.T  # world directions of the coarse rays
        dz = d[:, 2]
        zc = float(cam.position[2])
        rng_lo = np.full(dz.shape, FAR_M)
        up = dz > 1e-4
        rng_lo = np.where(up, np.minimum(-zc / np.where(up, dz, 1.0), FAR_M), rng_lo)
        veil_lo = np.clip(0.8 + 0.45 * dz, 0.3, 1.3) * self._vignette_lo
        sky_lo = None
        if float(dz.max()) > SNELL_COS:  # else no ray is in Snell's window
            sky_lo = np.clip((dz - SNELL_COS) / 0.15, 0.0, 1.0) ** 2  # soft-edged
        colour_lo = np.empty(0)
        if self._floor:
            # a camera on or under the floor (a caller's pose; the world keeps bodies above it) sees none
            down = (dz < -1e-4) & (zc > -self.floor_depth)
            reach = min(FAR_M, 1.5 * self.visibility_m + 5.0)
            tf = np.minimum(np.where(down, (-self.floor_depth - zc) / np.where(down, dz, -1.0), FAR_M), reach)
            rng_lo = np.where(down, tf, rng_lo)
            period = textures.TILE * textures.TEXEL_M
            hit = tf * d[:, :2].T.copy()  # (2, N): the floor point relative to the camera, x and y
            pos = cam.position[:2, None]
            tuv = (pos + hit) / textures.TEXEL_M
            tuv -= np.floor(tuv / textures.TILE) * textures.TILE  # what % gives, at a third of the cost
            # colour on the coarse grid from the low-frequency tile (padded by one texel for wrap)
            cuv = (tuv / 8.0 + 1.0 - 0.5).astype(np.float32)
            colour = cv2.remap(
                self._colour,
                cuv[0].reshape(lh, lw),
                cuv[1].reshape(lh, lw),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_WRAP,
            )
            light = self.water.ambient(self.floor_depth) * gain * 0.9
            fw = down.reshape(lh, lw)  # no floor along rays that go up
            colour_lo = [np.where(fw, c * light[ch], 0.0).astype(np.float32) for ch, c in enumerate(cv2.split(colour))]
            # unwrapped detail coordinates relative to a tile-aligned origin; they are wrapped after
            # upsampling, in the integer part of the fixed-point map
            origin = np.floor(cam.position[:2] / period) * period
            mxy_lo = ((cam.position[:2] - origin)[:, None] + hit) / textures.TEXEL_M
            mx_lo, my_lo = mxy_lo[0].reshape(lh, lw), mxy_lo[1].reshape(lh, lw)

        def up_(p: np.ndarray) -> np.ndarray:
            return cv2.resize(np.asarray(p, np.float32), (w, h), interpolation=cv2.INTER_LINEAR)

        rng_map, veil_factor = up_(rng_lo.reshape(lh, lw)), up_(veil_lo.reshape(lh, lw))
        if self._floor:
            radiance = np.empty((3, h, w), np.float32)
            # only image rows whose upsampling reads a coarse row with floor in it can show floor;
            # the others are zero radiance, and their texture lookups are skipped
            y0, y1 = self._floor_rows(down.reshape(lh, lw))
            radiance[:, :y0] = 0.0
            radiance[:, y1:] = 0.0
            if y1 > y0:
                # (one-channel resizes: OpenCV's two-channel one rounds differently)
                mx, my = up_(mx_lo)[y0:y1], up_(my_lo)[y0:y1]
                m1, m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
                m1 &= np.int16(textures.TILE - 1)  # wrap (the tile's size is a power of two)
                height_above = -self.floor_depth - zc
                tex = self._detail if abs(height_above) < 3.0 else self._detail_far
                detail = cv2.remap(tex, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
                # lum = detail / 128 · caustic factor · vignette; the 1/128 rides on the vignette
                # (exact, a power of two)
                lum = None
                if self.effects.caustics:
                    k = self._caustic_strength(self.floor_depth)
                    if k > 0.01:
                        frame = self._caustics[int(t * 8.0) % len(self._caustics)]
                        cn = frame.shape[0]
                        sc = np.float32(textures.TEXEL_M / 0.01)
                        mx *= sc
                        my *= sc
                        c1, c2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
                        c1 &= np.int16(cn - 1)
                        c = cv2.remap(frame, c1, c2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
                        fac = np.multiply(c, np.float32(k / 255.0), dtype=np.float32)
                        fac += np.float32(1.0)
                        lum = np.multiply(detail, fac, out=fac)
                if lum is None:
                    lum = np.multiply(detail, self._vignette_128[y0:y1], dtype=np.float32)
                else:
                    lum *= self._vignette_128[y0:y1]
                for ch in range(3):
                    np.multiply(up_(colour_lo[ch])[y0:y1], lum, out=radiance[ch, y0:y1])
        else:
            radiance = np.zeros((3, h, w), np.float32)
            y0, y1 = 0, 0
        if sky_lo is not None and float(sky_lo.max()) > 0:  # else the upsampled window is all zero too
            sky = up_(sky_lo.reshape(lh, lw))
            sky *= self._vignette
            radiance += sky[None] * (gain * np.float32(0.9))[:, None, None]
            y0, y1 = 0, h
        return radiance, rng_map, veil_factor, (y0, y1)

    def _floor_rows(self, down: np.ndarray) -> tuple[int, int]:
        """Image rows [y0, y1) whose linear upsampling touches a coarse row with a floor ray in it
        (``down``: the coarse grid's floor mask), with a row to spare on each side."""
        rows = np.flatnonzero(down.any(axis=1))
        if len(rows) == 0:
            return 0, 0
        src = self._row_source  # the coarse row above each image row in cv2.resize
        need = np.flatnonzero((src + 1 >= rows[0]) & (src <= rows[-1]))
        if len(need) == 0:
            return 0, 0
        return max(0, int(need[0]) - 1), min(self.camera.height, int(need[-1]) + 2)

    def _caustic_strength(self, depth: float) -> float:
        kd_g = float(self.water.kd[1])
        return 0.9 * math.exp(-kd_g * depth) * (1.0 if depth < 15.0 else max(0.0, 1.0 - (depth - 15.0) / 5.0))

    def _draw_robots(
        self, cam, targets, t, gain, radiance, rng_map, labels
    ) -> tuple[dict[str, TargetTruth], tuple[int, int]]:
        """Fill the robots into the planes; their truth, and the rows [y0, y1) they may cover."""
        h, w = self.camera.height, self.camera.width
        r_cw = cam.rotation.T
        parts_all: list[tuple] = []  # (depth, order, target index, first face, end face)
        drawn_faces: dict[int, _Faces] = {}
        boxes: dict[int, tuple] = {}
        for ti, tg in enumerate(targets):
            rel = tg.pose.position - cam.position
            dist = math.sqrt(float(rel.dot(rel)))  # what np.linalg.norm computes
            if dist > self.visibility_m + 1.0:
                continue
            centre_c = r_cw @ rel
            bound = 0.55 * tg.body.scale
            if centre_c[2] < -bound:
                continue
            if abs(centre_c[0]) - bound > max(centre_c[2] + bound, 0.0) * (w / 2 / self.f) + 0.05:
                continue
            if abs(centre_c[1]) - bound > max(centre_c[2] + bound, 0.0) * (h / 2 / self.f) + 0.05:
                continue
            drawn = self._target_parts(cam, tg, ti, t, gain, r_cw)
            if drawn is None:
                continue
            parts, faces, box = drawn
            parts_all.extend(parts)
            drawn_faces[ti] = faces
            boxes[ti] = (box, dist)
        if not parts_all:
            return {}, (0, 0)
        parts_all.sort(key=lambda p: (-p[0], p[1]))
        # one id per face in drawing order (far parts first); colour, range and owner by id
        faceid = np.zeros((h, w), np.uint16)
        cols, rngs, owner, sizes = [np.zeros((1, 3))], [np.zeros(1)], [0], [1]
        fid = 1
        for _, _, ti, i0, i1 in parts_all:
            faces = drawn_faces[ti]
            for pts in faces.pts[i0:i1]:
                cv2.fillConvexPoly(faceid, pts, (fid,), cv2.LINE_8, 4)
                fid += 1
            cols.append(faces.colours[i0:i1])
            rngs.append(faces.ranges[i0:i1])
            owner.append(ti + 1)
            sizes.append(i1 - i0)
        # only the robots' bounding box can hold face pixels
        x0 = max(0, math.floor(min(bx[0] for bx, _ in boxes.values())) - 2)
        y0 = max(0, math.floor(min(bx[1] for bx, _ in boxes.values())) - 2)
        x1 = min(w, math.ceil(max(bx[2] for bx, _ in boxes.values())) + 2)
        y1 = min(h, math.ceil(max(bx[3] for bx, _ in boxes.values())) + 2)
        rows = (y0, y1)
        sub = faceid[y0:y1, x0:x1]
        ys, xs = np.nonzero(sub)
        fids = sub[ys, xs]
        ys += y0
        xs += x0
        table = np.concatenate(cols).astype(np.float32).T  # (3, faces)
        rng_map[ys, xs] = np.concatenate(rngs).astype(np.float32)[fids]
        vig = self._vignette[ys, xs]
        radiance[:, ys, xs] = table[:, fids] * vig
        lab = np.repeat(np.array(owner, np.uint8), sizes)[fids]
        labels[ys, xs] = lab
        truth: dict[str, TargetTruth] = {}
        counts = np.bincount(lab, minlength=len(targets) + 1)
        contrast = self._contrast(radiance[:, ys, xs], rng_map[ys, xs], vig, lab, counts, cam, gain)
        for ti, ((x0, y0, x1, y1), dist) in boxes.items():
            visible = int(counts[ti + 1])
            if visible == 0:
                continue
            if contrast is None:
                if dist > self.visibility_m:
                    continue
            elif contrast[ti + 1] < self.visibility_contrast:
                continue
            inside = x0 >= 0 and y0 >= 0 and x1 <= w and y1 <= h
            overlapped = any(
                tj != ti and bx[0] < x1 and bx[2] > x0 and bx[1] < y1 and bx[3] > y0 for tj, (bx, _) in boxes.items()
            )
            # a silhouette wholly in the image and overlapped by nobody is all visible: skip the redraw
            full = (
                float(visible)
                if inside and not overlapped
                else self._silhouette_area(drawn_faces[ti], parts_all, ti, (x0, y0, x1, y1))
            )
            frac = min(1.0, visible / max(full, 1.0))
            box = Box.from_xyxy(x0 / w, y0 / h, x1 / w, y1 / h).clipped()
            c = math.inf if contrast is None else float(contrast[ti + 1])
            truth[targets[ti].id] = TargetTruth(box, frac, dist, c)
        return truth, rows

    def _contrast(self, signal, z, vig, owner, counts, cam: CameraPose, gain) -> np.ndarray | None:
        """Weber contrast (best channel) per owner id of the robot pixels: ``signal`` (3, n) their
        radiance before the water, ``z`` (n) their range, ``vig`` (n) the vignette there, ``owner``
        (n) their target id + 1. Each pixel against the veiling light it hides:
        ``J·e^(−β^D z) − V·e^(−β^B z)``, relative to ``V`` (what ``_water`` adds). None when
        attenuation or backscatter is off (no water to stand out from)."""
        fx, wt = self.effects, self.water
        if not (fx.attenuation and fx.backscatter):
            return None
        veil = (wt.veiling(cam.depth) * gain)[:, None] * vig[None, :]
        zz = z.astype(np.float64)
        diff = signal * wt.transmission(zz).T - veil * np.exp(-np.multiply.outer(wt.beta_b, zz))
        n = np.maximum(counts, 1).astype(np.float64)
        size = len(counts)
        rms = np.stack([np.sqrt(np.bincount(owner, diff[c] ** 2, size) / n) for c in range(3)])
        level = np.stack([np.bincount(owner, veil[c], size) / n for c in range(3)])
        return np.max(rms / np.maximum(level, 1e-9), axis=0)

    def _target_parts(self, cam, tg: Target, ti: int, t: float, gain, r_cw):
        """Visible faces of one robot, grouped by part, projected to pixels, shaded; and its box.

        Returns ``(parts, faces, box)``: ``parts`` as ``(depth, order, ti, first, end)`` slices of
        ``faces`` (a :class:`_Faces`, in part order), or ``None`` when no face is visible."""
        body = tg.body
        m = model(body.appearance, body.scale)
        d_roll, d_pitch = body.wobble(t, tg.gait_phase)
        r_wb = Pose(roll=tg.pose.roll + d_roll, pitch=tg.pose.pitch + d_pitch, yaw=tg.pose.yaw).rotation()
        quad, fnorm = m.flippers(t, body.gait_hz, body.flipper_amplitude_deg, tg.gait_phase)
        verts_b = np.concatenate([m.vertices, quad.reshape(-1, 3)])
        r_cb = r_cw @ r_wb
        t_c = r_cw @ (tg.pose.position - cam.position)
        verts_c = verts_b @ r_cb.T + t_c
        nparts = len(m.parts)
        normals_b = np.concatenate([m.face_normal, fnorm])
        centroids_b = np.concatenate([m.face_centroid, quad.mean(axis=1)])
        two_sided = m.all_two_sided
        n_c = normals_b @ r_cb.T
        c_c = centroids_b @ r_cb.T + t_c
        facing = np.einsum("ij,ij->i", n_c, c_c)
        visible = (facing < 0) | two_sided
        nz_w = (normals_b @ r_wb.T)[:, 2]
        nz = np.where(two_sided, np.abs(nz_w), nz_w)
        dist_c = np.linalg.norm(c_c, axis=1)
        light = self.water.ambient(-tg.pose.z) * gain
        caustic = 0.0
        if self.effects.caustics:
            k = self._caustic_strength(-tg.pose.z)
            if k > 0.01:
                frame = self._caustics[int(t * 8.0) % len(self._caustics)]
                n = frame.shape[0]
                caustic = k * frame[int(tg.pose.y / 0.01) % n, int(tg.pose.x / 0.01) % n] / 255.0
        shade = 0.35 + 0.55 * np.maximum(nz, 0.0) + 0.2 * np.minimum(1.0, np.abs(facing) / (dist_c + 1e-9))
        shade += caustic * np.maximum(nz, 0.0)
        cols = m.all_albedo * light * shade[:, None]
        z = verts_c[:, 2:3]
        px_all = self.f * verts_c[:, :2] / np.maximum(z, NEAR_M) + (self.cx, self.cy)
        pts_all = np.round(px_all * 16.0).astype(np.int32)
        behind = verts_c[:, 2] < NEAR_M
        face_behind = np.logical_or.reduceat(behind[m.flat_vertices], m.face_starts)
        # faces wholly in front of the near plane keep their projected vertices; the rest are clipped
        keep = visible.copy()
        polys: dict[int, np.ndarray] = {}
        for fi in np.flatnonzero(visible & face_behind):
            pc = _clip_near(verts_c[m.all_faces[fi]])
            if len(pc) < 3:
                keep[fi] = False
                continue
            polys[int(fi)] = self.f * pc[:, :2] / pc[:, 2:3] + (self.cx, self.cy)
        vis = np.flatnonzero(keep)
        if len(vis) == 0:
            return None
        faces = [m.all_faces[fi] for fi in vis.tolist()]
        if polys:
            at = {fi: i for i, fi in enumerate(vis.tolist())}
            clipped = {at[fi]: poly for fi, poly in polys.items() if fi in at}
            pts_list = [
                np.round(clipped[i] * 16.0).astype(np.int32) if i in clipped else pts_all[f]
                for i, f in enumerate(faces)
            ]
        else:
            clipped = {}
            pts_list = [pts_all[f] for f in faces]
        drawn = _Faces(pts_list, cols[vis], dist_c[vis], px_all, faces, clipped)
        part = m.all_part[vis]
        depth = c_c[vis, 2]
        starts = np.flatnonzero(np.r_[True, part[1:] != part[:-1]]).tolist()
        ends = starts[1:] + [len(vis)]
        # mean depth per part (sum / n is what np.mean computes, without its overhead)
        shell_depth = float(depth[starts[0] : ends[0]].sum() / (ends[0] - starts[0])) if part[0] == 0 else None
        parts = []
        for i0, i1 in zip(starts, ends, strict=True):
            pi = int(part[i0])
            if pi < nparts and bool(m.part_decal[pi]):
                if shell_depth is None:
                    continue
                parts.append((shell_depth, 1, ti, i0, i1))
            else:
                parts.append((float(depth[i0:i1].sum() / (i1 - i0)), 0, ti, i0, i1))
        if clipped:
            pts = np.concatenate(drawn.polys(0, len(vis)))
        else:
            pts = px_all[m.flat_vertices[keep[m.flat_face]]]
        x0, y0 = pts.min(axis=0) + 0.5
        x1, y1 = pts.max(axis=0) + 0.5
        return parts, drawn, (float(x0), float(y0), float(x1), float(y1))

    def _silhouette_area(self, faces: _Faces, parts_all, ti: int, bbox) -> float:
        """Pixel area of target ``ti``'s whole silhouette, unclipped and unoccluded."""
        x0, y0, x1, y1 = bbox
        bw, bh = max(x1 - x0, 1.0), max(y1 - y0, 1.0)
        s = min(1.0, 96.0 / max(bw, bh))
        cw, ch = int(math.ceil(bw * s)) + 2, int(math.ceil(bh * s)) + 2
        canvas = np.zeros((ch, cw), np.uint8)
        off = np.array([x0 - 0.5, y0 - 0.5])
        for _, _, tj, i0, i1 in parts_all:
            if tj != ti:
                continue
            for poly in faces.polys(i0, i1):
                pts = np.round((poly - off) * s * 16.0).astype(np.int32)
                cv2.fillConvexPoly(canvas, pts, (1,), cv2.LINE_8, 4)
        return float(np.count_nonzero(canvas)) / (s * s)

    # -- water and camera ----------------------------------------------------------------------------

    def _water(
        self,
        radiance,
        rng_map,
        veil_factor,
        cam: CameraPose,
        gain,
        t: float,
        snow: bool = True,
        rows: tuple[int, int] | None = None,
    ) -> np.ndarray:
        """Planar image after attenuation, forward scatter, backscatter and marine snow.

        Works in place on ``radiance`` (returned), one plane at a time through a scratch plane.
        ``rows`` [y0, y1): the radiance is zero outside them, so attenuation and forward scatter
        (which keep zero zero) only run there, plus the blur's reach; ``None`` = all rows."""
        fx, wt = self.effects, self.water
        h = rng_map.shape[0]
        a0, a1 = (0, h) if rows is None else rows
        direct = radiance
        tmp = np.empty_like(rng_map)
        if fx.attenuation and a1 > a0:
            neg_bd = -wt.beta_d.astype(np.float32)
            z, e = rng_map[a0:a1], tmp[a0:a1]
            for ch in range(3):
                np.multiply(z, neg_bd[ch], out=e)
                _exp(e)
                direct[ch, a0:a1] *= e
        if fx.forward_scatter and a1 > a0:
            b_g = float(wt.beta_b[1] - wt.beta_d[1])  # the scattered share of attenuation, green
            sigma = 0.8 + min(2.0, 1.5 * b_g)
            # rows within twice the kernel's radius of the signal see their real (zero) neighbours
            # through the block's border reflection too, so the block blurs as the whole image does
            margin = 2 * ((round(sigma * 8 + 1) | 1) // 2) + 2
            b0, b1 = max(0, a0 - margin), min(h, a1 + margin)
            wgt = np.multiply(rng_map[b0:b1], np.float32(0.25 * max(b_g, 0.05)))
            np.minimum(wgt, np.float32(0.85), out=wgt)
            blurred = tmp[b0:b1]
            for ch in range(3):
                plane = direct[ch, b0:b1]
                cv2.GaussianBlur(plane, (0, 0), sigma, dst=blurred)
                blurred -= plane
                cv2.accumulateProduct(blurred, wgt, plane)  # direct += (blurred − direct)·wgt
        if fx.backscatter:
            veil = (wt.veiling(cam.depth) * gain).astype(np.float32)
            neg_bb = -wt.beta_b.astype(np.float32)
            vf = veil_factor * self._vignette if veil_factor is not None else self._vignette
            for ch in range(3):
                np.multiply(rng_map, neg_bb[ch], out=tmp)
                _exp(tmp)
                v = float(veil[ch])
                cv2.addWeighted(tmp, -v, tmp, 0.0, v, dst=tmp)  # veil·(1 − e^(−β^B z))
                cv2.accumulateProduct(tmp, vf, direct[ch])
        if snow and fx.marine_snow > 0:
            self._snow(direct, cam, gain, t)
        return direct

    def _snow(self, img: np.ndarray, cam: CameraPose, gain, t: float) -> None:
        """Add marine snow (planar ``img``, in place): particles hashed into world cells."""
        h, w = self.camera.height, self.camera.width
        cell = 0.75 / max(self.effects.marine_snow, 0.05) ** (1 / 3)
        reach = min(4.0, self.visibility_m)
        drift = np.array([0.01 * math.sin(0.05 * t), 0.01 * math.cos(0.04 * t), -0.008 * t])
        # cells of a cube around the front half of the view frustum only
        p = cam.position - drift + cam.rotation[:, 2] * (reach / 2)
        half = 0.8 * reach
        lo = np.floor((p - half) / cell).astype(np.int64)
        hi = np.floor((p + half) / cell).astype(np.int64)
        key = (*lo.tolist(), *hi.tolist())
        if self._snow_cells is None or self._snow_cells[0] != key:
            # the particles of the block of cells: it changes only when the camera crosses a cell
            gx, gy, gz = (np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True))
            cells = np.stack(np.meshgrid(gx, gy, gz, indexing="ij"), axis=-1).reshape(-1, 3)
            u = _hash_uniform4(cells, self.seed * 7919 + 17)
            self._snow_cells = (key, (cells + u[:, :3]) * cell, u[:, 3])
        _, base, sizes = self._snow_cells
        pos = base + drift
        pc = (pos - cam.position) @ cam.rotation
        zc = pc[:, 2]
        keep = (zc > 0.12) & (zc < reach)
        pc, zc, size_u = pc[keep], zc[keep], sizes[keep]
        xs = self.f * pc[:, 0] / zc + self.cx
        ys = self.f * pc[:, 1] / zc + self.cy
        inside = (xs > -4) & (xs < w + 4) & (ys > -4) & (ys < h + 4)
        xs, ys, zc, size_u = xs[inside], ys[inside], zc[inside], size_u[inside]
        if len(xs) == 0:
            return
        size_m = 0.0005 * 10.0 ** (size_u.astype(np.float64) ** 2)  # 0.5–5 mm, mostly small
        r_px = self.f * size_m / zc
        defocus = 3.0 * np.maximum(0.0, 0.7 / zc - 1.0)  # nearer than ~0.7 m: out-of-focus blobs
        radius = np.maximum(r_px, defocus) + 0.4
        atten = np.exp(-float(self.water.beta_b[1]) * zc)
        bright = np.clip(atten * (0.25 + 1.5 * r_px) / (1.0 + 1.5 * defocus**2), 0.0, 1.0)
        layer = np.zeros((h, w), np.uint8)
        vi = np.round(bright * 255).astype(np.int32)
        shown = vi > 2  # fainter particles are not drawn
        xi = np.round(xs[shown] * 16).astype(np.int32).tolist()
        yi = np.round(ys[shown] * 16).astype(np.int32).tolist()
        ri = np.maximum(np.round(radius[shown] * 16).astype(np.int32), 8).tolist()
        for x, y, r, v in zip(xi, yi, ri, vi[shown].tolist(), strict=True):
            cv2.circle(layer, (x, y), r, v, -1, cv2.LINE_AA, 4)
        veil = self.water.veiling(cam.depth) * gain
        tint = 0.55 + 0.45 * veil / max(float(veil.max()), 1e-6)
        scale = (tint * 0.6 / 255.0).astype(np.float32)
        lay = layer.astype(np.float32)
        for ch in range(3):
            cv2.scaleAdd(lay, float(scale[ch]), img[ch], dst=img[ch])

    def _motion_kernel(self, length: float, angle: float) -> np.ndarray:
        key = (int(round(length * 2)), int(round(math.degrees(angle) / 15.0)) % 12)
        k = self._blur_kernels.get(key)
        if k is None:
            n = key[0] // 2 * 2 + 1
            k = np.zeros((n, n), np.float32)
            c = n // 2
            a = math.radians(key[1] * 15.0)
            p0 = (int(round(c - c * math.cos(a))), int(round(c - c * math.sin(a))))
            p1 = (int(round(c + c * math.cos(a))), int(round(c + c * math.sin(a))))
            cv2.line(k, p0, p1, 1.0, 1, cv2.LINE_AA)
            k /= k.sum()
            self._blur_kernels[key] = k
        return k

    def _noisy(self, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Poisson–Gaussian noise (Gaussian approximation, shot noise from the pixel's luminance)."""
        _, h, w = img.shape
        oy = int(rng.integers(0, self._noise.shape[1] - h))
        ox = int(rng.integers(0, self._noise.shape[2] - w))
        n = self._noise[:, oy : oy + h, ox : ox + w]
        lum = img[1] if img.shape[0] == 3 else img.mean(axis=0)
        sd = np.maximum(lum, np.float32(0.0))
        sd *= np.float32(1.0 / self.camera.full_well)
        sd += np.float32(self.camera.read_noise**2)
        np.sqrt(sd, out=sd)
        for ch in range(img.shape[0]):
            cv2.accumulateProduct(n[ch], sd, img[ch])  # img += n·sd
        return img

    def _sensor(self, img: np.ndarray, cam: CameraPose, rng: np.random.Generator) -> np.ndarray:
        """Planar linear image → H×W×3 uint8: motion blur, noise, gamma 2."""
        fx = self.effects
        if fx.motion_blur and self.camera.exposure_ms > 0:
            wx, wy, _ = cam.angular_rate
            # rotation about the camera's y (yaw) moves the image sideways, about x (pitch) vertically
            vx, vy = self.f * wy, -self.f * wx
            length = self.camera.exposure_ms * 1e-3 * math.hypot(vx, vy)
            if length >= 1.5:
                k = self._motion_kernel(min(length, 25.0), math.atan2(vy, vx))
                for ch in range(3):
                    img[ch] = cv2.filter2D(img[ch], -1, k)
        if fx.noise:
            img = self._noisy(img, rng)
        np.clip(img, 0.0, 1.0, out=img)
        np.sqrt(img, out=img)
        return cv2.merge([cv2.convertScaleAbs(img[ch], alpha=255.0) for ch in range(3)])


def _exp(x: np.ndarray) -> None:
    """``x ← e^x`` in place for float32 ``x``, as np.exp to an ulp or two and twice as fast.

    Arguments are floored at −60: e^−60 is already nothing on screen (and 1 − e^−60 is exactly 1),
    and below about −87 the results are subnormal floats, which make every later pass slow."""
    np.maximum(x, np.float32(-60.0), out=x)
    cv2.exp(x, x)


def _clip_near(pc: np.ndarray) -> np.ndarray:
    """Clip a convex polygon (n, 3) in camera coordinates to z ≥ NEAR_M (Sutherland–Hodgman)."""
    out = []
    n = len(pc)
    for i in range(n):
        a, b = pc[i], pc[(i + 1) % n]
        ina, inb = a[2] >= NEAR_M, b[2] >= NEAR_M
        if ina:
            out.append(a)
        if ina != inb:
            s = (NEAR_M - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out) if out else np.zeros((0, 3))
