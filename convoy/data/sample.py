"""One labelled image, whatever format it came from, the error every reader raises, and reading its pixels."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from convoy.types import Box


class DatasetError(ValueError):
    """A dataset file is missing or malformed; the message names the file (and line)."""


@dataclass(frozen=True)
class Sample:
    """An image file and the robot boxes in it (normalised ``cx, cy, w, h``; empty when none is visible).

    ``sequence`` and ``frame`` place it in a video when it comes from one (first-person sets, the
    paper's layout, MOTChallenge); single images have ``sequence = ""`` and their index as ``frame``.
    ``dont_care`` holds robots only partly in the image (the YOLO layout's class 1): a detection on
    one is neither right nor wrong (:func:`convoy.eval.metrics.outcome`).
    """

    image: Path
    boxes: tuple[Box, ...]
    sequence: str = ""
    frame: int = 0
    dont_care: tuple[Box, ...] = ()

    @property
    def truth(self) -> Box | None:
        """The box the single-target metrics score against: the largest one, or None."""
        return max(self.boxes, key=lambda b: b.area, default=None)


def load_image(path: Path) -> np.ndarray:
    """The image at ``path`` as an H×W×3 BGR uint8 array (what a detector takes); ``DatasetError`` if unreadable."""
    import cv2  # OpenCV only when pixels are read: listing a dataset stays light

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise DatasetError(f"{path}: not a readable image")
    return img
