"""WideYOLO: a region detector of ours, ReducedYOLO's shape moved to a 256×256 input and widened.

Not a network of the paper. ReducedYOLO spends about 100 M of its 105 M multiply-adds in its first
layer (16 filters of 7×7 over a 416×416 image upscaled from the 320×240 camera) and has 29 k
parameters for the rest. WideYOLO takes the camera image at 256×256 (a slight downscale), starts
with a 3×3 stride-2 layer and spends what that saves on width at the coarse scales::

    conv 16 3×3/2 → 128   maxpool 2/2 → 64
    conv 24 3×3 (64×64)   maxpool 2/2 → 32
    conv 48 3×3 (32×32)   maxpool 2/2 → 16
    conv 96 3×3 (16×16)   maxpool 2/2 → 8
    conv 192 3×3, conv 30 1×1 linear (8×8)

Batch norm and leaky ReLU (0.1) on every conv but the last, the same region head, anchors and
decoding as ReducedYOLO (an 8×8 grid). About 228 k parameters and 54 M multiply-adds.
"""

from __future__ import annotations

from itertools import pairwise

import torch
from torch import nn

from convoy.perception.models.layers import conv_bn_leaky, head

WIDTHS = (16, 24, 48, 96, 192)


class WideYOLO(nn.Module):
    """``forward`` maps (N, 3, 256, 256) in [0, 1] to raw (N, 30, 8, 8)."""

    grid = 8

    def __init__(self) -> None:
        super().__init__()
        layers: list[nn.Module] = [conv_bn_leaky(3, WIDTHS[0], 3, 2)]
        for c_in, c_out in pairwise(WIDTHS):
            layers += [nn.MaxPool2d(2, 2), conv_bn_leaky(c_in, c_out, 3)]
        self.features = nn.Sequential(*layers)
        self.head = head(WIDTHS[-1])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))
