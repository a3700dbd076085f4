"""The YOLOv2 region loss and the VGG loss reward the right boxes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from convoy.perception.models.losses import RegionLoss
from convoy.perception.models.region import ANCHORS
from convoy.perception.models.vgg import vgg_loss


def _perfect_raw(box: tuple[float, float, float, float], s: int = 6) -> torch.Tensor:
    """A raw output whose responsible anchor predicts ``box`` exactly with objectness ≈ 1, all others ≈ 0."""
    raw = torch.zeros(1, 30, s, s)
    raw[0, 4::6] = -12.0
    cx, cy, w, h = box
    i, j = int(cx * s), int(cy * s)
    inter = np.minimum(ANCHORS[:, 0], w) * np.minimum(ANCHORS[:, 1], h)
    a = int(np.argmax(inter / (ANCHORS[:, 0] * ANCHORS[:, 1] + w * h - inter)))

    def logit(p: float) -> float:
        return float(np.log(p / (1 - p)))

    raw[0, a * 6 + 0, j, i] = logit(cx * s - i)
    raw[0, a * 6 + 1, j, i] = logit(cy * s - j)
    raw[0, a * 6 + 2, j, i] = float(np.log(w / ANCHORS[a, 0]))
    raw[0, a * 6 + 3, j, i] = float(np.log(h / ANCHORS[a, 1]))
    raw[0, a * 6 + 4, j, i] = 12.0
    return raw


def test_region_loss_is_near_zero_for_a_perfect_prediction_and_larger_otherwise():
    box = (0.43, 0.61, 0.3, 0.2)
    loss = RegionLoss()
    target = torch.tensor([[box]])
    counts = torch.tensor([1])
    perfect, parts = loss(_perfect_raw(box), target, counts)
    assert float(perfect) < 1e-3, parts
    shifted, _ = loss(_perfect_raw((0.6, 0.3, 0.3, 0.2)), target, counts)
    assert float(shifted) > 1.0


def test_region_loss_pushes_objectness_down_on_empty_images():
    loss = RegionLoss()
    raw = torch.zeros(2, 30, 6, 6, requires_grad=True)
    value, parts = loss(raw, torch.zeros(2, 1, 4), torch.tensor([0, 0]))
    value.backward()
    assert parts["coord"] == 0 and parts["obj"] == 0 and parts["noobj"] > 0
    assert (raw.grad[:, 4::6] > 0).all()  # gradient descent lowers every objectness logit


def test_vgg_loss_is_l1_for_positives_plus_cross_entropy():
    pred = torch.tensor([[0.1, 0.2, 0.3, 0.4, 0.9], [0.5, 0.5, 0.5, 0.5, 0.2]])
    target = torch.tensor([[0.2, 0.2, 0.3, 0.2, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]])[:, :4]
    present = torch.tensor([1.0, 0.0])
    expected = ((0.1 + 0.0 + 0.0 + 0.2) - np.log(0.9) + -np.log(0.8)) / 2
    assert float(vgg_loss(pred, target, present)) == pytest.approx(expected, rel=1e-5)
