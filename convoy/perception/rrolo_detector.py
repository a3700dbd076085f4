"""The ``rrolo`` detector: ReducedYOLO per frame, then RROLO over the last n frames' features.

Weights: ``settings.weights`` (default ``weights/rrolo.pt`` beside the robot TOML) is the RROLO
file; the ReducedYOLO it reads features from is the default ``reduced_yolo`` weights of the same
place, and must be the very file RROLO was trained on (checked by digest). ``settings.backend``
runs the ReducedYOLO part; the LSTM runs in PyTorch (imported with this module, which the registry
imports only when an ``rrolo`` detector is built). History is cleared by ``reset()`` and when
frames are more than ``MAX_GAP_S`` apart.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from pathlib import Path

import numpy as np
import torch

from convoy.perception.detector import (
    Detector,
    check_image,
    check_time,
    create,
    default_threshold,
    default_weights_candidates,
    resolve_weights,
)
from convoy.perception.models.rrolo import frame_features, load_rrolo
from convoy.perception.models.weights import WeightsError, file_digest
from convoy.perception.registry import DETECTORS
from convoy.perception.settings import DetectorSettings
from convoy.types import Box, Detection

MAX_GAP_S = 1.0


@DETECTORS.register("rrolo")
class RROLODetector(Detector):
    """Recurrent ReducedYOLO (§IV-C): one box per frame with a confidence meant to track its IoU."""

    def __init__(self, settings: DetectorSettings, base_dir: Path) -> None:
        self.settings = settings
        path = resolve_weights(settings, base_dir)
        self.model, header = load_rrolo(path)
        self.steps = int(header["steps"])
        yolo_pt = next((p for p in default_weights_candidates("reduced_yolo", base_dir) if p.is_file()), None)
        if yolo_pt is None or file_digest(yolo_pt) != header["features_sha256"]:
            raise WeightsError(
                f"{path}: trained on ReducedYOLO weights with sha256 {header['features_sha256'][:12]}…, "
                f"found {yolo_pt or 'none'}; retrain RROLO on these features"
            )
        # The ReducedYOLO just checked (its default weights), with every box kept.
        self.yolo = create(dataclasses.replace(settings, name="reduced_yolo", weights="", confidence=0.0), base_dir)
        self.input_size = self.yolo.input_size
        self.meta = header.get("meta", {})
        self.threshold = default_threshold(settings, self.meta)
        torch.set_num_threads(settings.threads)
        self._history: deque[np.ndarray] = deque(maxlen=self.steps)
        self._last_t: float | None = None

    def reset(self) -> None:
        self._history.clear()
        self._last_t = None

    def detect(self, image: np.ndarray, t: float) -> list[Detection]:
        check_image(image)
        t = check_time(t)
        if self._last_t is not None and not 0 <= t - self._last_t <= MAX_GAP_S:
            self.reset()
        self._last_t = t
        raw = self.yolo.infer([image])[0]  # type: ignore[attr-defined]
        feats = frame_features(raw, self.yolo.decode(raw, 0.0))  # type: ignore[attr-defined]
        if not self._history:
            self._history.extend([feats] * self.steps)
        else:
            self._history.append(feats)
        x = torch.from_numpy(np.stack(self._history)[None])
        with torch.inference_mode():
            out = self.model(x)[0].numpy().astype(float)
        box = Box(*out[:4]).clipped()
        if out[4] < self.threshold or box.w <= 0 or box.h <= 0:
            return []
        return [Detection(box, float(min(max(out[4], 0.0), 1.0)))]
