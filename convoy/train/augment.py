"""Training-time augmentation, darknet-style: random crop with jitter, horizontal flip, HSV changes,
and (opt-in) extra water: more attenuation and backscatter, darker light, blur and sensor noise.

Pure functions of an image, its boxes and a numpy ``Generator``, so training is reproducible from a
seed. The output is already at the network's input size (one ``warpAffine`` does crop and resize).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from convoy.types import Box


@dataclass(frozen=True)
class AugmentSettings:
    """Darknet's ``[net]`` augmentation of the authors' cfgs: jitter 0.2, hue 0.1, saturation and exposure 1.5."""

    jitter: float = 0.2
    flip: bool = True
    hue: float = 0.1
    saturation: float = 1.5
    exposure: float = 1.5
    min_side_px: float = 2.0  # a box cut to less than this (in input pixels) is dropped
    water: float = 0.0  # probability of adding extra water (:func:`add_water`); 0 = the paper's augmentation

    def __post_init__(self) -> None:
        if not 0.0 <= self.water <= 1.0:
            raise ValueError(f"augment: water must be a probability in [0, 1], got {self.water!r}")


# Per-metre attenuation β (R, G, B) of Jerlov water types (UWCNN, Li et al. 2020), the range of waters
# :func:`add_water` draws from: clear ocean (I) to turbid coastal (7).
WATER_BETA = np.array(
    [
        [0.163, 0.040, 0.018],
        [0.174, 0.046, 0.025],
        [0.186, 0.051, 0.033],
        [0.223, 0.078, 0.062],
        [0.288, 0.122, 0.117],
        [0.288, 0.122, 0.134],
        [0.342, 0.198, 0.223],
        [0.400, 0.315, 0.400],
        [0.478, 0.494, 0.693],
    ]
)


NONE = AugmentSettings(jitter=0.0, flip=False, hue=0.0, saturation=1.0, exposure=1.0)


def _rand_scale(rng: np.random.Generator, s: float) -> float:
    if s <= 1.0:
        return 1.0
    v = rng.uniform(1.0, s)
    return v if rng.random() < 0.5 else 1.0 / v


def augment(
    image: np.ndarray, boxes: tuple[Box, ...], size: tuple[int, int], rng: np.random.Generator, s: AugmentSettings
) -> tuple[np.ndarray, tuple[Box, ...]]:
    """Crop (each side moved by up to ``jitter`` of the image), flip, resize to ``size``, change HSV.

    Returns the BGR uint8 image of ``size`` (w, h) and the boxes in its normalised coordinates.
    """
    import cv2

    ih, iw = image.shape[:2]
    ow, oh = size
    if s.jitter > 0:
        dw, dh = s.jitter * iw, s.jitter * ih
        left, right = rng.uniform(-dw, dw), rng.uniform(-dw, dw)
        top, bottom = rng.uniform(-dh, dh), rng.uniform(-dh, dh)
    else:
        left = right = top = bottom = 0.0
    cx0, cy0 = left, top
    cw, ch = iw - left - right, ih - top - bottom
    flip = s.flip and rng.random() < 0.5
    sx, sy = ow / cw, oh / ch
    if flip:
        m = np.array([[-sx, 0.0, ow + sx * cx0], [0.0, sy, -sy * cy0]])
    else:
        m = np.array([[sx, 0.0, -sx * cx0], [0.0, sy, -sy * cy0]])
    out = cv2.warpAffine(
        image, m, (ow, oh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(127, 127, 127)
    )
    new = []
    for b in boxes:
        x0, y0, x1, y1 = b.xyxy()
        px0, px1 = (x0 * iw - cx0) * sx, (x1 * iw - cx0) * sx
        py0, py1 = (y0 * ih - cy0) * sy, (y1 * ih - cy0) * sy
        if flip:
            px0, px1 = ow - px1, ow - px0
        px0, px1 = np.clip([px0, px1], 0, ow)
        py0, py1 = np.clip([py0, py1], 0, oh)
        if px1 - px0 >= s.min_side_px and py1 - py0 >= s.min_side_px:
            new.append(Box.from_xyxy(float(px0) / ow, float(py0) / oh, float(px1) / ow, float(py1) / oh))
    if s.hue or s.saturation > 1 or s.exposure > 1:
        hsv = cv2.cvtColor(out, cv2.COLOR_BGR2HSV).astype(np.float32)
        hsv[..., 0] = (hsv[..., 0] + rng.uniform(-s.hue, s.hue) * 180.0) % 180.0
        hsv[..., 1] *= _rand_scale(rng, s.saturation)
        hsv[..., 2] *= _rand_scale(rng, s.exposure)
        out = cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2BGR)
    if s.water > 0 and rng.random() < s.water:
        out = add_water(out, rng)
    return out, tuple(new)


def add_water(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Look through more water: ``I = J·t + B∞·(1 − t)`` with ``t = exp(−β·Δz)`` per channel.

    The classic image-formation model applied to the whole (already rendered) image: a Jerlov water
    type and an extra path of up to 4 m that keeps at least half the light, a veiling colour B∞ from ocean blue to coastal green (hue
    80–210°, value 0.15–0.6), light scaled by 0.5–1.1 (deeper or shallower), then sometimes a
    forward-scatter blur and Gaussian sensor noise. Shapes (and so the boxes) are unchanged: it
    widens the training waters towards darker and murkier ones than the renderer's tables.
    """
    import cv2

    beta = WATER_BETA[rng.integers(len(WATER_BETA))] * rng.uniform(0.7, 1.4)
    # the extra path leaves at least half the light on average over channels, so the robot stays visible
    path = rng.uniform(0.0, min(4.0, float(np.log(2.0) / beta.mean())))
    t = np.exp(-beta[::-1] * path)  # B, G, R order
    hsv = np.array([[[rng.uniform(40.0, 105.0), rng.uniform(128.0, 242.0), rng.uniform(38.0, 153.0)]]], np.uint8)
    veil = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR).reshape(3).astype(np.float32)
    out = image.astype(np.float32) * t.astype(np.float32) + veil * (1.0 - t).astype(np.float32)
    out *= rng.uniform(0.5, 1.1)
    if rng.random() < 0.3:
        out = cv2.GaussianBlur(out, (0, 0), rng.uniform(0.5, 1.5))
    if rng.random() < 0.5:
        out += rng.normal(0.0, rng.uniform(1.0, 6.0), out.shape).astype(np.float32)
    return np.clip(out, 0, 255).astype(np.uint8)
