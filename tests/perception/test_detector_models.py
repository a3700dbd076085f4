"""The networks are the paper's Tables I/II layer for layer, and the region head decodes as darknet's."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from convoy.perception.models import MODELS, spec
from convoy.perception.models.region import ANCHORS, decode, iou_matrix, nms


def _layers(model: nn.Module) -> list[tuple]:
    """(kind, out channels or pool size, kernel, stride) for every conv and pool, in order."""
    out = []
    for m in model.modules():
        if isinstance(m, nn.Conv2d):
            out.append(("conv", m.out_channels, m.kernel_size[0], m.stride[0]))
        elif isinstance(m, nn.MaxPool2d):
            out.append(("pool", m.kernel_size, m.stride))
    return out


def _sizes(model: nn.Module, size: int) -> list[int]:
    """Spatial side after each conv / pool on a size×size input."""
    sides: list[int] = []
    hooks = [
        m.register_forward_hook(lambda _m, _i, o: sides.append(o.shape[-1]))
        for m in model.modules()
        if isinstance(m, (nn.Conv2d, nn.MaxPool2d))
    ]
    with torch.no_grad():
        model.eval()(torch.zeros(1, 3, size, size))
    for h in hooks:
        h.remove()
    return sides


def test_reduced_yolo_is_table_ii():
    m = spec("reduced_yolo").build()
    assert _layers(m) == [
        ("conv", 16, 7, 2),
        ("pool", 4, 4),
        ("conv", 4, 1, 1),
        ("conv", 4, 1, 1),
        ("conv", 8, 3, 1),
        ("pool", 2, 2),
        ("conv", 8, 1, 1),
        ("conv", 8, 1, 1),
        ("conv", 16, 3, 1),
        ("pool", 2, 2),
        ("conv", 32, 3, 1),
        ("pool", 2, 2),
        ("conv", 64, 3, 1),
        ("conv", 30, 1, 1),
    ]
    assert _sizes(m, 416) == [208, 52, 52, 52, 52, 26, 26, 26, 26, 13, 13, 6, 6, 6]
    assert sum(isinstance(x, nn.BatchNorm2d) for x in m.modules()) == 9  # all convs but the head
    assert sum(isinstance(x, nn.LeakyReLU) for x in m.modules()) == 9


def test_tiny_yolov2_is_table_i():
    m = spec("tiny_yolov2").build()
    convs = [x for x in _layers(m) if x[0] == "conv"]
    assert convs == [("conv", c, 3, 1) for c in (16, 32, 64, 128, 256, 512, 1024, 1024)] + [("conv", 30, 1, 1)]
    conv_sides = [s for s, layer in zip(_sizes(m, 416), _layers(m), strict=True) if layer[0] == "conv"]
    assert conv_sides == [416, 208, 104, 52, 26, 13, 13, 13, 13]


def test_wide_yolo_is_its_docstring():
    m = spec("wide_yolo").build()
    assert _layers(m) == [
        ("conv", 16, 3, 2),
        ("pool", 2, 2),
        ("conv", 24, 3, 1),
        ("pool", 2, 2),
        ("conv", 48, 3, 1),
        ("pool", 2, 2),
        ("conv", 96, 3, 1),
        ("pool", 2, 2),
        ("conv", 192, 3, 1),
        ("conv", 30, 1, 1),
    ]
    assert _sizes(m, 256) == [128, 64, 64, 32, 32, 16, 16, 8, 8, 8]
    assert 220_000 < sum(p.numel() for p in m.parameters()) < 235_000


@pytest.mark.parametrize(
    "name, shape, fc_width, convs",
    [
        ("reduced_yolo", (30, 6, 6), None, 10),
        ("wide_yolo", (30, 8, 8), None, 6),
        ("tiny_yolov2", (30, 13, 13), None, 9),
        ("vgg16a", (5,), 128, 13),
        ("vgg16b", (5,), 128, 13),
        ("vgg16c", (5,), 228, 13),
        ("vgg15", (5,), 128, 12),
        ("vgg8", (5,), 128, 8),
    ],
)
def test_output_shapes_and_depths(name, shape, fc_width, convs):
    sp = spec(name)
    m = sp.build().eval()
    w, h = sp.input_size
    with torch.no_grad():
        y = m(torch.rand(2, 3, h, w))
    assert tuple(y.shape) == (2, *shape) == (2, *sp.output_shape)
    assert sum(isinstance(x, nn.Conv2d) for x in m.modules()) == convs
    if fc_width:
        widths = [x.out_features for x in m.modules() if isinstance(x, nn.Linear)]
        assert widths == [fc_width, fc_width, 5]
        assert float(y.min()) >= 0 and float(y.max()) <= 1  # sigmoid output


def test_vgg_variant_options():
    b = spec("vgg16b").build()
    assert any(isinstance(x, nn.PReLU) for x in b.modules())
    assert not any(isinstance(x, nn.BatchNorm1d) for x in b.modules())
    assert float(b.regularisation().detach()) > 0
    a = spec("vgg16a").build()
    assert sum(isinstance(x, nn.BatchNorm1d) for x in a.modules()) == 2
    assert float(a.regularisation()) == 0


def test_vgg_freeze_keeps_the_papers_trainable_convs():
    m = spec("vgg16c").build()
    m.freeze_pretrained()
    trainable = [c.weight.requires_grad for c in m.conv_layers()]
    assert trainable == [False] * 11 + [True, True]


def test_reduced_yolo_feature_length_is_1080():
    assert int(np.prod(spec("reduced_yolo").output_shape)) == 1080


def test_registry_covers_every_model():
    assert set(MODELS) == {"reduced_yolo", "wide_yolo", "tiny_yolov2", "vgg16a", "vgg16b", "vgg16c", "vgg15", "vgg8"}
    with pytest.raises(KeyError, match="known: reduced_yolo"):
        spec("yolo9000")


def _raw_with(
    cell: tuple[int, int], anchor: int, t: tuple[float, float, float, float, float], s: int = 6
) -> np.ndarray:
    raw = np.zeros((30, s, s), np.float32)
    raw[4::6] = -20.0  # every objectness off
    col, row = cell
    raw[anchor * 6 : anchor * 6 + 5, row, col] = t
    return raw


@pytest.mark.parametrize(
    "cell, anchor, t, box",
    [
        ((0, 0), 0, (0, 0, 0, 0, 0), (0.5 / 6, 0.5 / 6, ANCHORS[0][0], ANCHORS[0][1])),
        ((5, 2), 3, (0, 0, np.log(2), 0, 0), (5.5 / 6, 2.5 / 6, 2 * ANCHORS[3][0], ANCHORS[3][1])),
        ((3, 4), 4, (20, -20, 0, np.log(0.5), 0), (4 / 6, 4 / 6, ANCHORS[4][0], 0.5 * ANCHORS[4][1])),
    ],
)
def test_decode_places_boxes_as_darknet(cell, anchor, t, box):
    boxes, scores = decode(_raw_with(cell, anchor, t))
    best = int(np.argmax(scores))
    assert scores[best] == pytest.approx(0.5)
    np.testing.assert_allclose(boxes[best], box, atol=1e-5)
    assert (np.sort(scores)[:-1] < 1e-6).all()


def test_decode_rejects_wrong_shapes():
    with pytest.raises(ValueError, match=r"\(30, S, S\)"):
        decode(np.zeros((25, 6, 6)))


def test_nms_keeps_strongest_of_overlaps():
    boxes = np.array([[0.5, 0.5, 0.2, 0.2], [0.51, 0.5, 0.2, 0.2], [0.1, 0.1, 0.1, 0.1]])
    scores = np.array([0.6, 0.9, 0.3])
    assert nms(boxes, scores, 0.45, 10).tolist() == [1, 2]
    assert nms(boxes, scores, 0.45, 1).tolist() == [1]
    assert iou_matrix(boxes[:1], boxes[:1])[0, 0] == pytest.approx(1.0)


def test_imagenet_weights_load_from_a_torchvision_state_dict(tmp_path):
    from convoy.perception.models.vgg import _features, load_imagenet

    full, _, _ = _features(13)  # torchvision's vgg16().features layout
    torch.manual_seed(3)
    state = {f"features.{k}": v for k, v in full.state_dict().items()}
    state["classifier.0.weight"] = torch.zeros(4096, 25088)  # a real file has the classifier too: ignored
    path = tmp_path / "vgg16.pth"
    torch.save(state, path)
    m = spec("vgg8").build()
    assert load_imagenet(m, path) == 16  # 8 convs × (weight, bias)
    assert torch.equal(m.features[0].weight, state["features.0.weight"])
    assert not any(c.weight.requires_grad for c in m.conv_layers())
    state["features.0.weight"] = torch.zeros(64, 1, 3, 3)
    torch.save(state, path)
    with pytest.raises(ValueError, match=r"vgg16\.pth: features\.0\.weight has shape \(64, 1, 3, 3\)"):
        load_imagenet(spec("vgg8").build(), path)
