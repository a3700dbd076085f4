"""The detector interface: registry, input checks, weights errors, torch/ONNX Runtime agreement."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from convoy.perception.backends import onnx_metadata
from convoy.perception.detector import create
from convoy.perception.models import spec
from convoy.perception.models.weights import WeightsError, file_digest, save_weights
from convoy.perception.registry import DETECTORS
from convoy.perception.settings import DetectorSettings
from convoy.settings import ConfigError, build


@pytest.fixture(scope="module")
def weights_dir(tmp_path_factory) -> Path:
    """A robot dir with random-init ReducedYOLO weights in weights/reduced_yolo.pt (objectness pushed up)."""
    d = tmp_path_factory.mktemp("robot")
    torch.manual_seed(0)
    model = spec("reduced_yolo").build()
    with torch.no_grad():
        model.head.bias[4::6] = 3.0  # make a random net fire, so decoding has boxes to return
    save_weights(d / "weights" / "reduced_yolo.pt", "reduced_yolo", model, {"threshold": 0.3})
    return d


def _image(h: int = 240, w: int = 320) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_available_lists_the_papers_detectors():
    assert {"reduced_yolo", "tiny_yolov2", "vgg16a", "vgg16b", "vgg16c", "vgg15", "vgg8"} <= set(DETECTORS)


def test_unknown_detector_is_a_config_error_listing_known_ones(weights_dir):
    with pytest.raises(ConfigError, match="detector.name must be one of .*reduced_yolo.*, got 'yolo9000'"):
        create(DetectorSettings(name="yolo9000"), weights_dir)


def test_settings_reject_an_unknown_backend():
    with pytest.raises(ConfigError, match="backend must be one of 'torch', 'onnx'"):
        build(DetectorSettings, {"backend": "tensorrt"}, source="robots/x.toml", prefix="detector")


@pytest.mark.parametrize("backend", ["torch", "onnx"])
def test_detect_returns_normalised_boxes_strongest_first(weights_dir, backend):
    det = create(DetectorSettings(backend=backend, confidence=0.0), weights_dir)
    assert det.name == "reduced_yolo" and det.input_size == (416, 416)
    for shape in ((240, 320), (416, 416), (31, 57)):
        dets = det.detect(_image(*shape), 0.0)
        assert dets, "a net with raised objectness must fire"
        conf = [d.confidence for d in dets]
        assert conf == sorted(conf, reverse=True)
        for d in dets:
            x0, y0, x1, y1 = d.box.xyxy()
            assert 0 <= x0 <= x1 <= 1 and 0 <= y0 <= y1 <= 1


def test_confidence_floor_drops_weak_boxes(weights_dir):
    det = create(DetectorSettings(backend="torch", confidence=0.999), weights_dir)
    assert all(d.confidence >= 0.999 for d in det.detect(_image(), 0.0))


@pytest.mark.parametrize(
    "image, message",
    [
        (np.zeros((240, 320), np.uint8), r"shape \(240, 320\)"),
        (np.zeros((240, 320, 4), np.uint8), r"shape \(240, 320, 4\)"),
        (np.zeros((240, 320, 3), np.float32), "dtype float32"),
        (np.zeros((0, 320, 3), np.uint8), "must not be empty"),
        ([[1, 2, 3]], "got list"),
    ],
)
def test_bad_images_raise_value_errors_naming_what_came(weights_dir, image, message):
    det = create(DetectorSettings(backend="torch"), weights_dir)
    with pytest.raises(ValueError, match=message):
        det.detect(image, 0.0)


def test_bad_time_is_rejected(weights_dir):
    det = create(DetectorSettings(backend="torch"), weights_dir)
    with pytest.raises(ValueError, match="finite time"):
        det.detect(_image(), float("nan"))


def test_torch_and_onnx_agree_to_1e4(weights_dir):
    a = create(DetectorSettings(backend="torch"), weights_dir)
    b = create(DetectorSettings(backend="onnx"), weights_dir)
    images = [_image(), _image(100, 150)]
    np.testing.assert_allclose(a.infer(images), b.infer(images), atol=1e-4)


def test_onnx_is_exported_once_and_tagged_with_the_pt_digest(weights_dir):
    create(DetectorSettings(backend="onnx"), weights_dir)
    onnx_path = weights_dir / "weights" / "reduced_yolo.onnx"
    meta = onnx_metadata(onnx_path)
    assert meta["convoy.model"] == "reduced_yolo"
    assert meta["convoy.source_sha256"] == file_digest(weights_dir / "weights" / "reduced_yolo.pt")
    mtime = onnx_path.stat().st_mtime_ns
    create(DetectorSettings(backend="onnx"), weights_dir)
    assert onnx_path.stat().st_mtime_ns == mtime  # reused, not re-exported


def test_onnx_session_has_one_thread_and_no_spinning(weights_dir):
    det = create(DetectorSettings(backend="onnx"), weights_dir)
    opts = det.backend.session.get_session_options()
    assert opts.intra_op_num_threads == 1
    assert opts.get_session_config_entry("session.intra_op.allow_spinning") == "0"
    assert opts.get_session_config_entry("session.inter_op.allow_spinning") == "0"


def test_missing_default_weights_say_where_they_were_looked_for(tmp_path):
    with pytest.raises(WeightsError, match=r"no weights for detector 'vgg8': looked in .*weights/vgg8\.pt"):
        create(DetectorSettings(name="vgg8", backend="torch"), tmp_path)


@pytest.mark.parametrize("backend", ["torch", "onnx"])
def test_corrupt_weights_file_is_named(tmp_path, backend):
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"\x80\x02not a torch file at all")
    with pytest.raises(WeightsError, match=r"broken\.pt: not a readable weights file"):
        create(DetectorSettings(weights=str(bad), backend=backend), tmp_path)


def test_truncated_weights_file_is_named(tmp_path, weights_dir):
    data = (weights_dir / "weights" / "reduced_yolo.pt").read_bytes()
    bad = tmp_path / "truncated.pt"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(WeightsError, match=r"truncated\.pt"):
        create(DetectorSettings(weights=str(bad), backend="torch"), tmp_path)


def test_weights_of_another_model_are_refused(tmp_path, weights_dir):
    with pytest.raises(WeightsError, match="holds weights of model 'reduced_yolo', expected 'tiny_yolov2'"):
        create(
            DetectorSettings(
                name="tiny_yolov2", weights=str(weights_dir / "weights" / "reduced_yolo.pt"), backend="torch"
            ),
            tmp_path,
        )


def test_weights_with_wrong_shapes_are_refused(tmp_path):
    model = spec("reduced_yolo").build()
    state = model.state_dict()
    path = tmp_path / "w.pt"
    save_weights(path, "reduced_yolo", model)
    blob = torch.load(path, weights_only=True)
    blob["state_dict"]["head.weight"] = torch.zeros(25, 64, 1, 1)
    torch.save(blob, path)
    assert "head.weight" in state
    with pytest.raises(WeightsError, match=r"w\.pt: head\.weight has shape \(25, 64, 1, 1\)"):
        create(DetectorSettings(weights=str(path), backend="torch"), tmp_path)


def test_a_foreign_onnx_file_is_refused(tmp_path):
    bad = tmp_path / "x.onnx"
    bad.write_bytes(b"garbage")
    with pytest.raises(WeightsError, match=r"x\.onnx: not a loadable ONNX model"):
        create(DetectorSettings(weights=str(bad), backend="onnx"), tmp_path)


def test_relative_weights_resolve_against_the_robot_dir(weights_dir):
    det = create(DetectorSettings(weights="weights/reduced_yolo.pt", backend="torch"), weights_dir)
    assert det.weights_path == weights_dir / "weights" / "reduced_yolo.pt"


@pytest.mark.parametrize("backend", ["torch", "onnx"])
def test_confidence_defaults_to_the_threshold_stored_with_the_weights(weights_dir, backend):
    assert create(DetectorSettings(backend=backend), weights_dir).threshold == pytest.approx(0.3)
    assert create(DetectorSettings(backend=backend, confidence=0.7), weights_dir).threshold == 0.7
    with pytest.raises(ConfigError, match=r"detector\.confidence must be ≤ 1"):
        build(DetectorSettings, {"confidence": 1.5}, prefix="detector")
