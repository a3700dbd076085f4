"""Detectors: the interface the agent calls, a registry by name, and the paper's CNN detectors.

A :class:`Detector` turns one camera image into boxes with confidences::

    det = create(robot.detector, base_dir=robot.source.parent)   # DetectorSettings from the TOML
    for d in det.detect(frame.image, frame.stamp):               # strongest first
        d.box.cx, d.box.cy, d.box.w, d.box.h, d.confidence       # normalised to the input image

Built in: ``reduced_yolo`` and ``tiny_yolov2`` (YOLOv2 region heads, paper Tables I/II), our
``wide_yolo`` (the same head at 256×256, :mod:`convoy.perception.models.wide_yolo`) and the VGG16
variants ``vgg16a``, ``vgg16b``, ``vgg16c``, ``vgg15``, ``vgg8`` (§IV-A-1); the others (``rrolo``,
``mdpm``, ``model_free``) live in their own modules, and every name is in
:data:`convoy.perception.registry.DETECTORS` (a new detector: one module plus its line there).
Importing this module is light (numpy); torch, ONNX Runtime and OpenCV are imported when a detector
is created, torch only for the torch backend.

Weights: ``settings.weights`` empty means the shipped ``weights/<name>.pt`` next to the robot TOML
(``<base_dir>/weights/``, then the repository's ``robots/weights/``). The ONNX backend runs the
``.onnx`` file beside it when that file was exported from exactly this ``.pt`` (checked by digest),
and otherwise exports one on first use (beside the ``.pt`` when writable, else under
``~/.cache/convoy/onnx/``). A path ending in ``.onnx`` is run as is.
"""

from __future__ import annotations

import math
import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from convoy.files import shipped
from convoy.perception.backends import OnnxBackend, TorchBackend, onnx_for, onnx_metadata
from convoy.perception.models import region, spec
from convoy.perception.models.weights import WeightsError, load_model
from convoy.perception.registry import DETECTORS
from convoy.perception.settings import DetectorSettings
from convoy.types import Box, Detection

REPO_WEIGHTS = shipped("robots") / "weights"
"""The shipped weights (``robots/weights/``, installed as package data), the last place default weights are looked for."""

WEIGHTS_ENV = "CONVOY_WEIGHTS"
"""Folders (``os.pathsep``-separated) searched for default weights after the robot's own and before the shipped ones."""


class Detector(ABC):
    """Finds the robot ahead in an image.

    ``detect(image, t)`` takes an H×W×3 uint8 BGR image of any size and the time it was taken (s), and
    returns the detections at or above the configured confidence, highest confidence first, with
    boxes normalised to that image. A stateless detector ignores ``t``; a temporal one (RROLO) uses
    it to know when its history is too old. ``reset()`` forgets any history.
    """

    name: str = ""
    input_size: tuple[int, int] = (0, 0)
    """(width, height) of the network input; images are resized to it."""

    @abstractmethod
    def detect(self, image: np.ndarray, t: float) -> list[Detection]: ...

    def reset(self) -> None:
        """Forget any state carried between frames (no-op for stateless detectors)."""
        return None


def create(settings: DetectorSettings, base_dir: Path | str = ".") -> Detector:
    """The detector ``settings.name`` with its weights resolved against ``base_dir`` (the robot TOML's folder).

    Raises ``ConfigError`` for an unknown name (listing the known ones) and ``WeightsError`` for
    weights that are missing or do not fit.
    """
    return DETECTORS.create(settings.name, settings, Path(base_dir))


def check_image(image: Any) -> np.ndarray:
    """``image`` if it is a non-empty H×W×3 uint8 array, else ``ValueError`` saying what it got."""
    if not isinstance(image, np.ndarray):
        raise ValueError(f"detect: image must be an H×W×3 uint8 numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"detect: image must be an H×W×3 uint8 array, got shape {image.shape} dtype {image.dtype}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"detect: image must not be empty, got shape {image.shape}")
    return image


def check_time(t: float) -> float:
    if not isinstance(t, (int, float)) or isinstance(t, bool) or not math.isfinite(t):
        raise ValueError(f"detect: t must be a finite time in seconds, got {t!r}")
    return float(t)


def to_blob(images: Sequence[np.ndarray], size: tuple[int, int]) -> np.ndarray:
    """BGR uint8 images → float32 NCHW RGB batch in [0, 1], each resized (bilinear, no letterbox) to ``size``.

    The one preprocessing of every network here, in training and at inference.
    """
    import cv2

    for img in images:
        check_image(img)
    return cv2.dnn.blobFromImages(list(images), 1.0 / 255.0, size, swapRB=True, crop=False)


WEIGHTS_SUFFIX = {"mdpm": ".json"}
"""Detectors whose weights file is not a ``.pt`` (MDPM's learnt colour model is JSON)."""


def default_weights_candidates(name: str, base_dir: Path) -> list[Path]:
    """Where the default weights of detector ``name`` are looked for: the robot's folder, ``$CONVOY_WEIGHTS``, shipped."""
    env = [Path(d).expanduser() for d in os.environ.get(WEIGHTS_ENV, "").split(os.pathsep) if d]
    suffix = WEIGHTS_SUFFIX.get(name, ".pt")
    out = [d / f"{name}{suffix}" for d in (base_dir / "weights", base_dir / "robots" / "weights", *env, REPO_WEIGHTS)]
    unique: dict[Path, Path] = {}
    for p in out:
        unique.setdefault(p.resolve(), p)  # the first of the candidates that are one file
    return list(unique.values())


def resolve_weights(settings: DetectorSettings, base_dir: Path) -> Path:
    """The weights file the settings name (relative to ``base_dir``), or the shipped default; ``WeightsError`` if none."""
    if settings.weights:
        p = Path(settings.weights).expanduser()
        p = p if p.is_absolute() else base_dir / p
        if not p.is_file():
            raise WeightsError(f"{p}: detector.weights file not found")
        return p
    candidates = default_weights_candidates(settings.name, base_dir)
    for p in candidates:
        if p.is_file():
            return p
    tried = ", ".join(str(p) for p in candidates)
    raise WeightsError(
        f"no weights for detector {settings.name!r}: looked in {tried}; train them (`convoy train --model "
        f"{settings.name}`) or set detector.weights"
    )


def default_threshold(settings: DetectorSettings, meta: dict[str, Any]) -> float:
    """The confidence floor: the settings' when set, else the weights' stored threshold, else 0.5."""
    if settings.confidence is not None:
        return float(settings.confidence)
    stored = meta.get("threshold")
    return float(stored) if isinstance(stored, (int, float)) and 0 <= stored <= 1 else 0.5


class NetworkDetector(Detector):
    """A CNN detector run by a torch or ONNX Runtime backend; subclasses decode the raw output.

    ``infer(images)`` returns the raw network outputs of a batch, ``decode(raw)`` one image's
    detections; ``detect`` is the two on one image. ``threshold`` is the confidence floor in use
    (:func:`default_threshold`).
    """

    def __init__(self, settings: DetectorSettings, base_dir: Path) -> None:
        path = resolve_weights(settings, base_dir)
        meta: dict[str, Any] = {}
        if settings.backend == "onnx":
            if path.suffix == ".onnx":
                held = onnx_metadata(path).get("convoy.model", self.name)
                if held != self.name:
                    raise WeightsError(f"{path}: holds model {held!r}, expected {self.name!r}")
            else:
                path = onnx_for(path, self.name)
            backend: Any = OnnxBackend(path, settings.threads)
            stored = onnx_metadata(path).get("convoy.threshold")
            if stored is not None:
                meta["threshold"] = float(stored)
        else:
            if path.suffix == ".onnx":
                raise WeightsError(f"{path}: the torch backend needs a .pt weights file, got an ONNX model")
            model, meta = load_model(path, expected=self.name)
            backend = TorchBackend(model, settings.threads)
        self._attach(settings, backend, path, meta)

    def _attach(self, settings: DetectorSettings, backend: Any, weights_path: Path, meta: dict[str, Any]) -> None:
        """Run the detector on ``backend``; ``WeightsError`` if the network's output does not fit."""
        sp = spec(self.name or settings.name)
        self.settings, self.backend, self.weights_path, self.meta = settings, backend, weights_path, meta
        self.input_size, self.output_shape = sp.input_size, sp.output_shape
        self.threshold = default_threshold(settings, meta)
        probe = backend.run(np.zeros((1, 3, self.input_size[1], self.input_size[0]), np.float32))
        if tuple(probe.shape[1:]) != self.output_shape:
            raise WeightsError(
                f"{weights_path}: network outputs {tuple(probe.shape[1:])}, {self.name} needs {self.output_shape}"
            )

    @classmethod
    def with_backend(cls, settings: DetectorSettings, backend: Any) -> NetworkDetector:
        """This detector around an already-built backend (an in-memory model while training, a bench engine)."""
        self = cls.__new__(cls)
        self._attach(settings, backend, Path("<memory>"), {})
        return self

    def infer(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """Raw network outputs (N, *output_shape) of a batch of BGR images."""
        return self.backend.run(to_blob(images, self.input_size))

    @abstractmethod
    def decode(self, raw: np.ndarray, confidence: float | None = None) -> list[Detection]:
        """One image's detections from its raw output, at ``confidence`` (default: :attr:`threshold`)."""

    def detect(self, image: np.ndarray, t: float) -> list[Detection]:
        check_image(image)
        check_time(t)
        return self.decode(self.infer([image])[0])

    def detect_many(self, images: Sequence[np.ndarray]) -> list[list[Detection]]:
        """``detect`` over a batch in one network call (for evaluation)."""
        return [self.decode(r) for r in self.infer(images)]


class RegionDetector(NetworkDetector):
    """A YOLOv2 region-head detector: decode, confidence floor, non-maximum suppression."""

    def decode(self, raw: np.ndarray, confidence: float | None = None) -> list[Detection]:
        floor = self.threshold if confidence is None else confidence
        boxes, scores = region.decode(raw)
        sel = np.flatnonzero(scores >= floor)
        if sel.size == 0:
            return []
        keep = sel[region.nms(boxes[sel], scores[sel], self.settings.nms_iou, self.settings.max_detections)]
        out = []
        for i in keep:
            box = Box(*(float(v) for v in boxes[i])).clipped()
            if box.w > 0 and box.h > 0:
                out.append(Detection(box, float(min(max(scores[i], 0.0), 1.0))))
        return out


class VGGDetector(NetworkDetector):
    """A VGG-variant detector: one box ``(x, y, w, h)`` (top-left) and a presence probability ``p``."""

    def decode(self, raw: np.ndarray, confidence: float | None = None) -> list[Detection]:
        floor = self.threshold if confidence is None else confidence
        x, y, w, h, p = (float(v) for v in np.asarray(raw, dtype=np.float64).reshape(5))
        if p < floor or w <= 0 or h <= 0:
            return []
        box = Box(x + w / 2, y + h / 2, w, h).clipped()
        return [Detection(box, min(max(p, 0.0), 1.0))] if box.w > 0 and box.h > 0 else []


@DETECTORS.register("reduced_yolo")
class ReducedYOLODetector(RegionDetector):
    """ReducedYOLO (paper Table II): 416×416, 6×6×30, about 29 k parameters."""


@DETECTORS.register("tiny_yolov2")
class TinyYOLOv2Detector(RegionDetector):
    """TinyYOLOv2 (paper Table I): 416×416, 13×13×30, about 15.8 M parameters."""


@DETECTORS.register("wide_yolo")
class WideYOLODetector(RegionDetector):
    """WideYOLO (ours, :mod:`convoy.perception.models.wide_yolo`): 256×256, 8×8×30, about 228 k parameters."""


def _vgg(name: str) -> type[VGGDetector]:
    doc = f"The paper's {name} (224×224, one box)."
    cls = type(f"{name.upper()}Detector", (VGGDetector,), {"__doc__": doc, "__module__": __name__})
    return DETECTORS.register(name)(cls)


for _name in ("vgg16a", "vgg16b", "vgg16c", "vgg15", "vgg8"):
    _vgg(_name)
