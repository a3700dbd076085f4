"""TinyYOLOv2 (paper Table I, the authors' ``tiny-yolo.cfg`` with one class): 9 convolutions, 13×13×30.

conv 3×3 16, 32, 64, 128, 256, 512, each followed by a 2×2 maxpool of stride 2 except the sixth
(stride 1, so the grid stays 13×13; darknet pads it on the right and bottom), then conv 3×3 1024,
conv 3×3 1024 and the linear 1×1 conv of 30 = 5 anchors × (4 + 1 + 1) channels. Batch norm and
leaky ReLU on every conv but the last. About 15.8 M parameters (63 MB).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from convoy.perception.models.layers import conv_bn_leaky, head


class _SamePool(nn.Module):
    """Darknet's 2×2/1 maxpool: pad one pixel on the right and bottom (replicate), keep the size."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.max_pool2d(F.pad(x, (0, 1, 0, 1), mode="replicate"), 2, 1)


class TinyYOLOv2(nn.Module):
    """TinyYOLOv2; ``forward`` maps (N, 3, 416, 416) in [0, 1] to raw (N, 30, 13, 13)."""

    grid = 13

    def __init__(self) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = 3
        for i, width in enumerate((16, 32, 64, 128, 256, 512)):
            layers.append(conv_bn_leaky(c, width, 3))
            layers.append(nn.MaxPool2d(2, 2) if i < 5 else _SamePool())
            c = width
        layers += [conv_bn_leaky(512, 1024, 3), conv_bn_leaky(1024, 1024, 3)]
        self.features = nn.Sequential(*layers)
        self.head = head(1024)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))
