"""The shipped detectors (ReducedYOLO, WideYOLO): load on both backends, ONNX files current, model cards."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from convoy.perception.backends import onnx_metadata
from convoy.perception.detector import REPO_WEIGHTS, create
from convoy.perception.models.weights import file_digest, read_weights
from convoy.perception.settings import DetectorSettings

PT = REPO_WEIGHTS / "reduced_yolo.pt"
SHIPPED = ("reduced_yolo", "wide_yolo")
pytestmark = pytest.mark.skipif(not PT.is_file(), reason="robots/weights/reduced_yolo.pt not shipped in this checkout")
each_shipped = pytest.mark.parametrize("name", SHIPPED)


@each_shipped
def test_shipped_weights_are_trained_and_documented(name):
    meta = read_weights(REPO_WEIGHTS / f"{name}.pt")["meta"]
    assert meta["trained"]["model"] == name and 0 < meta["threshold"] < 1
    assert meta["val"]["precision"] >= 0.95
    card = (REPO_WEIGHTS / f"{name}.md").read_text()
    assert f"--seed {meta['trained']['seed']}" in card and "first-person" in card


@each_shipped
def test_shipped_onnx_was_exported_from_the_shipped_pt(name):
    pt = REPO_WEIGHTS / f"{name}.pt"
    meta = onnx_metadata(pt.with_suffix(".onnx"))
    assert meta["convoy.source_sha256"] == file_digest(pt)


@each_shipped
def test_shipped_detector_agrees_on_both_backends(name, tmp_path):
    pt = REPO_WEIGHTS / f"{name}.pt"
    a = create(DetectorSettings(name=name, backend="onnx"), tmp_path)  # falls back to the repository's weights
    b = create(DetectorSettings(name=name, backend="torch"), tmp_path)
    assert Path(a.weights_path) == pt.with_suffix(".onnx") and Path(b.weights_path) == pt
    img = np.random.default_rng(0).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    np.testing.assert_allclose(a.infer([img]), b.infer([img]), atol=1e-4)
    assert a.threshold == b.threshold == pytest.approx(read_weights(pt)["meta"]["threshold"])


@pytest.fixture(scope="module")
def first_person_s100(tmp_path_factory):
    """The model cards' seed-100 first-person set, rendered afresh."""
    from convoy.data.generate import generate
    from convoy.data.reader import read_dataset

    root = tmp_path_factory.mktemp("fp100")
    generate("first-person", 1500, 100, root, sequence_length=150)
    return read_dataset(root)


@each_shipped
def test_shipped_detector_meets_the_first_person_targets(name, first_person_s100, tmp_path):
    """The model card's headline, reproduced: the documented test set rendered afresh and scored."""
    from convoy.eval.detection import run_detector, score_run

    det = create(DetectorSettings(name=name, backend="onnx", confidence=0.0), tmp_path)
    _, row = score_run(run_detector(det, first_person_s100))
    assert row["precision"] >= 0.95 and row["recall"] >= 0.90, row
    assert row["iou"] >= 0.65 and row["lfr"] <= 0.25, row
