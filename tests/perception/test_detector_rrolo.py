"""RROLO: features, windows, the paper's loss, training on sequences, and the stateful detector."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from convoy.data.generate import generate
from convoy.data.reader import read_dataset
from convoy.perception.detector import create
from convoy.perception.models import spec
from convoy.perception.models.rrolo import (
    FEATURES,
    INPUT,
    RROLO,
    frame_features,
    latest_box,
    load_rrolo,
    rrolo_loss,
    save_rrolo,
    windows,
)
from convoy.perception.models.weights import WeightsError, save_weights
from convoy.perception.settings import DetectorSettings
from convoy.train.rrolo import RROLOSettings, train_rrolo
from convoy.types import Box, Detection


def test_frame_features_are_1080_plus_the_best_box():
    raw = np.arange(1080, dtype=np.float32).reshape(30, 6, 6)
    f = frame_features(raw, [Detection(Box(0.2, 0.3, 0.1, 0.1), 0.4), Detection(Box(0.5, 0.6, 0.2, 0.3), 0.9)])
    assert f.shape == (INPUT,) == (1086,)
    assert f[:30].tolist() == raw[:, 0, 0].tolist()  # (row, column, channel) order
    assert f[1080:].tolist() == pytest.approx([0, 0.5, 0.6, 0.2, 0.3, 0.9])
    assert frame_features(raw, [])[1080:].tolist() == [0] * 6
    with pytest.raises(ValueError, match=r"\(30, 6, 6\)"):
        frame_features(np.zeros((30, 13, 13)), [])


def test_windows_end_at_each_frame_and_repeat_the_first():
    f = np.arange(4, dtype=np.float32)[:, None].repeat(INPUT, 1)
    w = windows(f, 3)
    assert w.shape == (4, 3, INPUT)
    assert w[:, :, 0].tolist() == [[0, 0, 0], [0, 0, 1], [0, 1, 2], [1, 2, 3]]


def test_loss_prefers_the_right_box_and_calibrated_confidence():
    gt = torch.tensor([[0.5, 0.5, 0.2, 0.2]])
    right = rrolo_loss(torch.tensor([[0.5, 0.5, 0.2, 0.2, 1.0]]), gt, torch.tensor([1.0]))
    wrong = rrolo_loss(torch.tensor([[0.2, 0.7, 0.1, 0.4, 1.0]]), gt, torch.tensor([1.0]))
    assert float(right) == pytest.approx(0.0, abs=1e-6) and float(wrong) > 0.1
    absent_low = rrolo_loss(torch.tensor([[0.5, 0.5, 0.2, 0.2, 0.0]]), gt, torch.tensor([0.0]))
    absent_high = rrolo_loss(torch.tensor([[0.5, 0.5, 0.2, 0.2, 1.0]]), gt, torch.tensor([0.0]))
    assert float(absent_low) == 0.0 and float(absent_high) == pytest.approx(0.5 * 0.5)


@pytest.mark.parametrize("layers", [1, 2])
def test_rrolo_shapes(layers):
    m = RROLO(layers=layers).eval()
    with torch.no_grad():
        y = m(torch.zeros(2, 3, INPUT))
    assert y.shape == (2, 5) and float(y.min()) >= 0 and float(y.max()) <= 1
    assert m.lstm.num_layers == layers and m.lstm.hidden_size == INPUT
    assert [x.out_features for x in m.head if isinstance(x, torch.nn.Linear)] == [1086, 256, 32, 5]


def _window(boxes):
    """A (1, n, 1086) window whose frames carry ReducedYOLO boxes ``(cx, cy, w, h, conf)`` or None."""
    x = torch.randn(1, len(boxes), INPUT)
    x[0, :, FEATURES:] = 0
    for k, b in enumerate(boxes):
        if b is not None:
            x[0, k, FEATURES + 1 :] = torch.tensor(b)
    return x


def test_latest_box_is_the_most_recent_frame_with_a_detection():
    a, b = (0.2, 0.3, 0.1, 0.2, 0.7), (0.6, 0.5, 0.3, 0.1, 0.4)
    assert latest_box(_window([a, b, None]))[0].tolist() == pytest.approx(b)
    assert latest_box(_window([a, None, None]))[0].tolist() == pytest.approx(a)
    assert latest_box(_window([None, b, a]))[0].tolist() == pytest.approx(a)
    assert latest_box(_window([None, None, None]))[0].tolist() == [0] * 5


def test_residual_rrolo_starts_as_reduced_yolos_detection_and_learns_a_correction(tmp_path):
    torch.manual_seed(0)
    m = RROLO(residual=True).eval()
    box = (0.4, 0.55, 0.25, 0.15, 0.9)
    x = _window([None, box, None])
    with torch.no_grad():
        y = m(x)[0]
    assert y.tolist() == pytest.approx(box, abs=1e-6)  # box and confidence both ReducedYOLO's
    # a few steps towards a shifted truth move the box off ReducedYOLO's
    gt = torch.tensor([[0.45, 0.55, 0.25, 0.15]])
    opt = torch.optim.Adam(m.parameters(), lr=1e-3)
    m.train()
    for _ in range(30):
        loss = rrolo_loss(m(x), gt, torch.tensor([1.0]))
        opt.zero_grad()
        loss.backward()
        opt.step()
    m.eval()
    with torch.no_grad():
        moved = float(m(x)[0, 0])
    assert abs(moved - 0.45) < abs(box[0] - 0.45)
    # the flag travels with the file; the paper's head stays the default
    save_rrolo(tmp_path / "r.pt", m, 3, "0" * 64, {})
    back, header = load_rrolo(tmp_path / "r.pt")
    assert back.residual and header["residual"] is True
    with torch.no_grad():
        assert torch.equal(back(x), m(x))
    save_rrolo(tmp_path / "paper.pt", RROLO(), 3, "0" * 64, {})
    assert not RROLO().residual and not load_rrolo(tmp_path / "paper.pt")[0].residual


def test_train_and_detect_end_to_end(tmp_path):
    generate("first-person", 24, 3, tmp_path / "fp", sequence_length=8)
    robot = tmp_path / "robot"
    torch.manual_seed(0)
    save_weights(robot / "weights" / "reduced_yolo.pt", "reduced_yolo", spec("reduced_yolo").build())
    rs = RROLOSettings(steps=3, layers=1, epochs=1, batch=8)
    summary = train_rrolo(
        rs,
        read_dataset(tmp_path / "fp"),
        robot / "weights" / "reduced_yolo.pt",
        robot / "weights" / "rrolo.pt",
        log=lambda m: None,
    )
    assert summary["best_epoch"] == 1
    meta = load_rrolo(robot / "weights" / "rrolo.pt")[1]["meta"]
    assert {"precision", "recall", "iou", "lfr"} <= set(meta["val_reduced_yolo"]) and not meta["trained"]["residual"]
    det = create(DetectorSettings(name="rrolo", backend="onnx", confidence=0.0), robot)
    img = np.zeros((240, 320, 3), np.uint8)
    outs = [det.detect(img, k / 15) for k in range(4)]
    assert all(len(o) == 1 for o in outs)
    det.reset()
    assert det.detect(img, 100.0)[0] == outs[0][0]  # after a reset the history is rebuilt from one frame
    # a different ReducedYOLO beside it: the features no longer match what RROLO learnt
    other = tmp_path / "other"
    shutil.copytree(robot, other)
    torch.manual_seed(1)
    save_weights(other / "weights" / "reduced_yolo.pt", "reduced_yolo", spec("reduced_yolo").build())
    with pytest.raises(WeightsError, match="trained on ReducedYOLO weights with sha256"):
        create(DetectorSettings(name="rrolo"), other)


def test_rrolo_needs_sequences(tmp_path):
    generate("third-person", 2, 0, tmp_path / "tp")
    with pytest.raises(ValueError, match="RROLO trains on sequences"):
        train_rrolo(RROLOSettings(epochs=1), read_dataset(tmp_path / "tp"), Path("unused.pt"), tmp_path / "r.pt")
