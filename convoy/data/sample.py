"""One labelled image, whatever format it came from, and the error every reader raises."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from convoy.types import Box


class DatasetError(ValueError):
    """A dataset file is missing or malformed; the message names the file (and line)."""


@dataclass(frozen=True)
class Sample:
    """An image file and the robot boxes in it (normalised ``cx, cy, w, h``; empty when none is visible).

    ``sequence`` and ``frame`` place it in a video when it comes from one (first-person sets, the
    paper's layout, MOTChallenge); single images have ``sequence = ""`` and their index as ``frame``.
    """

    image: Path
    boxes: tuple[Box, ...]
    sequence: str = ""
    frame: int = 0

    @property
    def truth(self) -> Box | None:
        """The box the single-target metrics score against: the largest one, or None."""
        return max(self.boxes, key=lambda b: b.area, default=None)
