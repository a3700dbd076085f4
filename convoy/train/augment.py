"""Training-time augmentation, darknet-style: random crop with jitter, horizontal flip, HSV changes.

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
    out = cv2.warpAffine(image, m, (ow, oh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(127, 127, 127))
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
    return out, tuple(new)
