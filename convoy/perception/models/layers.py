"""Building blocks shared by the YOLO-style networks."""

from __future__ import annotations

import math

import torch
from torch import nn


def conv_bn_leaky(c_in: int, c_out: int, k: int, stride: int = 1) -> nn.Sequential:
    """Darknet's ``[convolutional] batch_normalize=1 activation=leaky``: conv (no bias), BN, leaky ReLU 0.1.

    Padding is ``k // 2`` as darknet's ``pad=1`` gives, so a stride-1 conv keeps the size.
    """
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, k, stride, k // 2, bias=False), nn.BatchNorm2d(c_out), nn.LeakyReLU(0.1, inplace=True)
    )


def head(c_in: int, anchors: int = 5, classes: int = 1) -> nn.Conv2d:
    """The final linear 1×1 conv of a region head: ``anchors × (4 + 1 + classes)`` channels (30).

    The objectness biases start at logit(0.01), so an untrained net predicts "no robot" everywhere
    instead of 0.5; this keeps the no-object term from swamping the first updates (a choice of ours,
    not darknet's).
    """
    conv = nn.Conv2d(c_in, anchors * (5 + classes), 1, 1, 0, bias=True)
    with torch.no_grad():
        conv.bias.view(anchors, 5 + classes)[:, 4].fill_(math.log(0.01 / 0.99))
    return conv
