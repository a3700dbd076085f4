"""A model-free tracker baseline from OpenCV, standing in for the paper's TLD.

The paper compared its learnt detectors with model-free trackers, which need no training but must
be given the target's first box and then follow whatever looks like it. OpenCV 5's main modules
ship ``TrackerMIL`` (multiple-instance learning, Babenko et al. 2009: an online boosted appearance
model updated each frame, no model file) and DNN trackers (``TrackerNano``, ``TrackerVit``,
``TrackerDaSiamRPN``) that need ONNX model files none of which can be downloaded here; TLD, KCF
and CSRT live in opencv-contrib, which is not installed. So the baseline is MIL, and the class
accepts any OpenCV tracker factory for users who have the others.

:class:`ModelFreeTracker` is detector-like: ``detect(image, t) -> list[Detection]``. It is
initialised with :meth:`init` (a first box, e.g. the ground truth of the first frame, as OTB and
the paper's comparison do) or, if ``reinit_from`` is given, from any detector's confident box
whenever it has lost the target. It reports a box with confidence 1 while OpenCV says the
target is tracked, and nothing after OpenCV reports a failure (MIL rarely does: it drifts instead,
which is the weakness the paper's comparison shows). A robot TOML names it ``model_free``
(:func:`from_settings`: re-initialised from ReducedYOLO).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from convoy.perception.detector import Detector, create
from convoy.perception.registry import DETECTORS
from convoy.perception.settings import DetectorSettings
from convoy.settings import setting
from convoy.types import Box, Detection


@dataclass(frozen=True)
class ModelFreeSettings:
    """Parameters of :class:`ModelFreeTracker`."""

    algorithm: str = setting("mil", choices=("mil",), doc="OpenCV tracker (MIL is the one with no model file)")
    min_size_px: int = setting(8, ge=1, doc="an initial box smaller than this (pixels) is not used")
    reinit_confidence: float = setting(0.5, ge=0, le=1, doc="least confidence of a detection used to re-initialise")


def _opencv_factory(name: str) -> Callable[[], Any]:
    import cv2

    return {"mil": cv2.TrackerMIL.create}[name]


class ModelFreeTracker(Detector):
    """An OpenCV single-object tracker behind the detector interface (see the module docstring)."""

    def __init__(
        self,
        settings: ModelFreeSettings | None = None,
        *,
        factory: Callable[[], Any] | None = None,
        reinit_from: Any | None = None,
    ) -> None:
        self.settings = settings if settings is not None else ModelFreeSettings()
        self._factory = factory if factory is not None else _opencv_factory(self.settings.algorithm)
        self._reinit_from = reinit_from
        self._tracker: Any | None = None

    def reset(self) -> None:
        """Forget the target."""
        self._tracker = None

    def init(self, image: np.ndarray, box: Box) -> bool:
        """Start tracking ``box`` (normalised) in ``image``; False if the box is too small to use."""
        h, w = image.shape[:2]
        b = box.clipped()
        x0, y0 = int(round((b.cx - b.w / 2) * w)), int(round((b.cy - b.h / 2) * h))
        bw, bh = int(round(b.w * w)), int(round(b.h * h))
        if min(bw, bh) < self.settings.min_size_px:
            return False
        self._tracker = self._factory()
        self._tracker.init(image, (x0, y0, bw, bh))
        return True

    def detect(self, image: np.ndarray, t: float) -> list[Detection]:
        """The tracked box in this frame, or none (not initialised, or OpenCV lost the target)."""
        if self._tracker is None and self._reinit_from is not None:
            dets = [d for d in self._reinit_from.detect(image, t) if d.confidence >= self.settings.reinit_confidence]
            if dets:
                self.init(image, max(dets, key=lambda d: d.confidence).box)
            return dets[:1]
        if self._tracker is None:
            return []
        ok, rect = self._tracker.update(image)
        if not ok:
            self._tracker = None
            return []
        h, w = image.shape[:2]
        x, y, bw, bh = (float(v) for v in rect)
        box = Box.from_xyxy(x / w, y / h, (x + bw) / w, (y + bh) / h).clipped()
        return [Detection(box, 1.0)] if box.w > 0 and box.h > 0 else []


@DETECTORS.register("model_free")
def from_settings(settings: DetectorSettings, config_dir: Path) -> ModelFreeTracker:
    """MIL re-initialised from ReducedYOLO with this robot's weights, backend and thread settings."""
    learned = create(dataclasses.replace(settings, name="reduced_yolo"), config_dir)
    return ModelFreeTracker(ModelFreeSettings(), reinit_from=learned)
