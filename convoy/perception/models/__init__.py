"""The detector networks (PyTorch): the paper's ReducedYOLO, TinyYOLOv2 and VGG16 variants, and our WideYOLO.

Each network is described by a :class:`ModelSpec` in :data:`MODELS`: how to build it, its input
size, and which head it has (``"region"``: a YOLOv2 grid of 5 anchors × (4 box, objectness, 1 class)
decoded by :mod:`.region`; ``"vgg"``: one box and a presence probability, see :mod:`.vgg`). Importing
this package (and :mod:`.region`) does not import torch; :meth:`ModelSpec.build` does.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ModelSpec:
    """How to build one network and what its input and output look like."""

    name: str
    factory: str  # "module:callable", called with ``args``
    input_size: tuple[int, int]  # (width, height) in pixels
    head: str  # "region" or "vgg"
    grid: int = 0  # region head only: cells per side
    args: tuple[Any, ...] = ()

    def build(self) -> Any:
        """A freshly initialised ``torch.nn.Module`` of this network (imports torch)."""
        module, attr = self.factory.split(":")
        return getattr(importlib.import_module(module), attr)(*self.args)

    @property
    def output_shape(self) -> tuple[int, ...]:
        """Shape of one image's raw output: (30, grid, grid) for a region head, (5,) for VGG."""
        return (30, self.grid, self.grid) if self.head == "region" else (5,)


_VGG = ("vgg16a", "vgg16b", "vgg16c", "vgg15", "vgg8")

MODELS: dict[str, ModelSpec] = {
    "reduced_yolo": ModelSpec(
        "reduced_yolo", "convoy.perception.models.reduced_yolo:ReducedYOLO", (416, 416), "region", 6
    ),
    "wide_yolo": ModelSpec("wide_yolo", "convoy.perception.models.wide_yolo:WideYOLO", (256, 256), "region", 8),
    "tiny_yolov2": ModelSpec("tiny_yolov2", "convoy.perception.models.tiny_yolo:TinyYOLOv2", (416, 416), "region", 13),
    **{n: ModelSpec(n, "convoy.perception.models.vgg:build", (224, 224), "vgg", 0, (n,)) for n in _VGG},
}
"""Every network by name."""


def spec(name: str) -> ModelSpec:
    """The spec of network ``name``; ``KeyError`` names the known ones."""
    try:
        return MODELS[name]
    except KeyError:
        raise KeyError(f"unknown model {name!r}; known: {', '.join(MODELS)}") from None
