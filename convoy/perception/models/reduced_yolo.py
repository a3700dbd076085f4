"""ReducedYOLO (paper Table II): 10 convolutions, 416×416 input, a 6×6 grid of 30 channels.

Layer for layer as the table lists it::

    conv 16 7×7/2 → 208   maxpool 4×4/4 → 52
    conv 4 1×1, conv 4 1×1, conv 8 3×3         (52×52)   maxpool 2/2 → 26
    conv 8 1×1, conv 8 1×1, conv 16 3×3        (26×26)   maxpool 2/2 → 13
    conv 32 3×3 (13×13)                                   maxpool 2/2 → 6
    conv 64 3×3, conv 30 1×1 linear             (6×6)

Batch norm and leaky ReLU (0.1) on every conv but the last. The 2×2/2 pool from 13 to 6 floors
(darknet pads it to 7; the table says 6, and 6·6·30 = 1080 is the feature length the authors'
RROLO code uses). About 29 k parameters (a 0.1 MB weights file).
"""

from __future__ import annotations

import torch
from torch import nn

from convoy.perception.models.layers import conv_bn_leaky, head


class ReducedYOLO(nn.Module):
    """The paper's ReducedYOLO; ``forward`` maps (N, 3, 416, 416) in [0, 1] to raw (N, 30, 6, 6)."""

    grid = 6

    def __init__(self) -> None:
        super().__init__()
        self.features = nn.Sequential(
            conv_bn_leaky(3, 16, 7, 2),
            nn.MaxPool2d(4, 4),
            conv_bn_leaky(16, 4, 1),
            conv_bn_leaky(4, 4, 1),
            conv_bn_leaky(4, 8, 3),
            nn.MaxPool2d(2, 2),
            conv_bn_leaky(8, 8, 1),
            conv_bn_leaky(8, 8, 1),
            conv_bn_leaky(8, 16, 3),
            nn.MaxPool2d(2, 2),
            conv_bn_leaky(16, 32, 3),
            nn.MaxPool2d(2, 2),
            conv_bn_leaky(32, 64, 3),
        )
        self.head = head(64)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))
