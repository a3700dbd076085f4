"""Images with binary robot masks (SUIM-style ``<stem>.jpg`` + ``<stem>robot_mask.bmp``): the box is the mask's extent.

A mask file is any ``*mask.bmp`` / ``*mask.png`` whose name, with ``robot_mask`` or ``_mask`` removed,
is the stem of an image in the same folder. Pixels > 127 are the robot; an all-black mask means no
robot. This is how the two real photographs in ``../shared/data/real-robots`` are read.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from convoy.data.sample import DatasetError, Sample
from convoy.data.yolo import IMAGE_SUFFIXES
from convoy.types import Box

_MASK_SUFFIXES = ("robot_mask", "_mask", "mask")


def _pairs(root: Path) -> list[tuple[Path, Path]]:
    images = {p.stem: p for p in root.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and "mask" not in p.stem}
    out = []
    for m in sorted(root.iterdir()):
        if m.suffix.lower() not in (".bmp", ".png") or not m.stem.endswith("mask"):
            continue
        for suffix in _MASK_SUFFIXES:
            if m.stem.endswith(suffix) and m.stem[: -len(suffix)] in images:
                out.append((images[m.stem[: -len(suffix)]], m))
                break
    return out


def is_mask_dir(root: Path) -> bool:
    return Path(root).is_dir() and bool(_pairs(Path(root)))


def read_masks(root: Path) -> list[Sample]:
    """One sample per image that has a mask, sorted by image name."""
    import cv2

    root = Path(root)
    pairs = _pairs(root)
    if not pairs:
        raise DatasetError(f"{root}: no <image> + <image>robot_mask.bmp pairs")
    out = []
    for i, (img, mask_path) in enumerate(sorted(pairs)):
        mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise DatasetError(f"{mask_path}: not a readable mask image")
        ys, xs = np.nonzero(mask > 127)
        h, w = mask.shape
        boxes: tuple[Box, ...] = ()
        if xs.size:
            x0, y0, x1, y1 = float(xs.min()) / w, float(ys.min()) / h, float(xs.max() + 1) / w, float(ys.max() + 1) / h
            boxes = (Box.from_xyxy(x0, y0, x1, y1),)
        out.append(Sample(img, boxes, "", i))
    return out
