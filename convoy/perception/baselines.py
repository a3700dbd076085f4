"""The paper's non-learned baselines behind the detector registry, so a robot TOML can name them.

- ``mdpm``: the frequency-domain periodic-motion tracker (:mod:`convoy.perception.mdpm`), which
  looks for flippers beating at 1–3 Hz; no weights.
- ``model_free``: OpenCV's model-free tracker (:mod:`convoy.perception.model_free`, MIL standing in
  for TLD), (re-)initialised from the learned detector's confident box whenever it has lost the
  target (the detector is ``reduced_yolo`` with this robot's weights settings).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from convoy.perception.detector import Detector, create, register
from convoy.perception.mdpm import MDPMDetector, MDPMSettings
from convoy.perception.model_free import ModelFreeSettings, ModelFreeTracker
from convoy.perception.settings import DetectorSettings
from convoy.types import Detection


@register("mdpm")
class MDPM(Detector):
    """MDPM with its default parameters (the paper's 1–3 Hz band)."""

    input_size = None

    def __init__(self, settings: DetectorSettings, base_dir: Path | str = ".") -> None:
        self._impl = MDPMDetector(MDPMSettings())

    def reset(self) -> None:
        self._impl = MDPMDetector(self._impl.settings)

    def detect(self, image: np.ndarray, t: float) -> list[Detection]:
        return self._impl.detect(image, t)


@register("model_free")
class ModelFree(Detector):
    """OpenCV MIL, re-initialised from ReducedYOLO when it has lost the target."""

    input_size = None

    def __init__(self, settings: DetectorSettings, base_dir: Path | str = ".") -> None:
        self._learned = create(dataclasses.replace(settings, name="reduced_yolo"), base_dir)
        self._impl = ModelFreeTracker(ModelFreeSettings(), reinit_from=self._learned)

    def reset(self) -> None:
        self._impl = ModelFreeTracker(self._impl.settings, reinit_from=self._learned)

    def detect(self, image: np.ndarray, t: float) -> list[Detection]:
        return self._impl.detect(image, t)
