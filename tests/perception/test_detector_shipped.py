"""The shipped ReducedYOLO: loads on both backends, its ONNX file is current, it has a model card."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from convoy.perception.backends import onnx_metadata
from convoy.perception.detector import REPO_WEIGHTS, create
from convoy.perception.models.weights import file_digest, read_weights
from convoy.perception.settings import DetectorSettings

PT = REPO_WEIGHTS / "reduced_yolo.pt"
pytestmark = pytest.mark.skipif(not PT.is_file(), reason="robots/weights/reduced_yolo.pt not shipped in this checkout")


def test_shipped_weights_are_trained_and_documented():
    meta = read_weights(PT)["meta"]
    assert meta["trained"]["model"] == "reduced_yolo" and 0 < meta["threshold"] < 1
    assert meta["val"]["precision"] >= 0.95
    card = (REPO_WEIGHTS / "reduced_yolo.md").read_text()
    assert f"--seed {meta['trained']['seed']}" in card and "first-person" in card


def test_shipped_onnx_was_exported_from_the_shipped_pt():
    meta = onnx_metadata(PT.with_suffix(".onnx"))
    assert meta["convoy.source_sha256"] == file_digest(PT)


def test_default_detector_agrees_on_both_backends(tmp_path):
    a = create(DetectorSettings(backend="onnx"), tmp_path)  # falls back to the repository's weights
    b = create(DetectorSettings(backend="torch"), tmp_path)
    assert Path(a.weights_path) == PT.with_suffix(".onnx") and Path(b.weights_path) == PT
    img = np.random.default_rng(0).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    np.testing.assert_allclose(a.infer([img]), b.infer([img]), atol=1e-4)
    assert a.threshold == b.threshold == pytest.approx(read_weights(PT)["meta"]["threshold"])


def test_shipped_detector_meets_the_first_person_targets(tmp_path):
    """The model card's headline, reproduced: the documented test set rendered afresh and scored."""
    from convoy.data.generate import generate
    from convoy.data.reader import read_dataset
    from convoy.eval.detection import run_detector, score_run

    generate("first-person", 1500, 100, tmp_path / "fp100", sequence_length=150)
    samples = read_dataset(tmp_path / "fp100")
    det = create(DetectorSettings(backend="onnx", confidence=0.0), tmp_path)
    _, row = score_run(run_detector(det, samples))
    assert row["precision"] >= 0.95 and row["recall"] >= 0.90, row
    assert row["iou"] >= 0.65 and row["lfr"] <= 0.25, row
