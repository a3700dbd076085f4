"""MDPM's learnt pre-filter: the colour model and amplitude threshold fitted on labelled frames, its file, its errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from convoy.data.generate import generate
from convoy.data.reader import read_dataset
from convoy.data.sample import DatasetError, Sample
from convoy.perception.detector import create
from convoy.perception.mdpm import ColourModel, MDPMDetector, MDPMSettings, load_mdpm, save_mdpm
from convoy.perception.models.weights import WeightsError
from convoy.perception.settings import DetectorSettings
from convoy.train.mdpm import fit_colour, fit_mdpm
from convoy.types import Box
from tests.conftest import run_convoy

ORANGE = (20, 120, 240)  # BGR


def flapping_sequence(root: Path, name: str, n: int = 45, fps: float = 15.0, seed: int = 0) -> list[Sample]:
    """Blue-green water with an orange paddle swinging at 2 Hz as it drifts right; its box labelled."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    out = []
    for k in range(n):
        img = np.empty((240, 320, 3), np.uint8)
        img[:] = (150, 110, 40)
        img = np.clip(img.astype(int) + rng.integers(-12, 13, img.shape), 0, 255).astype(np.uint8)
        x = 100 + k
        y = int(120 + 24 * math.sin(2 * math.pi * 2.0 * k / fps))
        img[y - 10 : y + 10, x : x + 50] = ORANGE
        path = root / f"{name}-{k:04d}.png"
        cv2.imwrite(str(path), img)
        box = Box.from_xyxy(x / 320, (120 - 34) / 240, (x + 50) / 320, (120 + 34) / 240)
        out.append(Sample(path, (box,), sequence=name, frame=k))
    return out


@pytest.fixture(scope="module")
def frames(tmp_path_factory) -> list[Sample]:
    root = tmp_path_factory.mktemp("flap")
    return flapping_sequence(root, "a", seed=0) + flapping_sequence(root, "b", seed=1)


def test_colour_model_finds_the_robots_colour_not_the_water(frames):
    colour = fit_colour(frames)
    hsv = cv2.cvtColor(np.array([[ORANGE, (150, 110, 40), (0, 0, 255)]], np.uint8), cv2.COLOR_BGR2HSV)
    robot, water, unseen = colour.map(hsv)[0]
    assert robot > 200 and water < 30 and unseen < 30  # a colour never seen is not robot-like


def test_fitted_mdpm_finds_the_paddle_and_round_trips_its_file(frames, tmp_path):
    out = tmp_path / "mdpm.json"
    summary = fit_mdpm(
        frames, out, colour_frames=60, amplitude_sequences=2, amplitudes=(0.01, 0.04, 0.5), log=lambda m: None
    )
    assert summary["settings"]["mask"] == "learnt"
    assert summary["settings"]["min_amplitude"] < 0.5  # a threshold nothing passes is never the best
    assert [h["min_amplitude"] for h in summary["history"]] == [0.01, 0.04, 0.5]
    settings, colour, meta = load_mdpm(out)
    assert settings.mask == "learnt" and meta["trained"]["amplitude_frames"] == len(frames)
    det = create(DetectorSettings(name="mdpm", weights=str(out)), tmp_path)
    assert isinstance(det, MDPMDetector) and det.colour is not None
    hits = []
    for s in frames[:45]:
        d = det.detect(cv2.imread(str(s.image)), s.frame / 15.0)
        hits.append(bool(d) and d[0].box.iou(s.truth) > 0.1 and 0.5 <= d[0].confidence < 1.0)
    assert sum(hits[15:]) >= 0.8 * len(hits[15:])


def test_learnt_mask_needs_a_colour_model():
    with pytest.raises(ValueError, match="needs a colour model"):
        MDPMDetector(MDPMSettings(mask="learnt"))


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", "not an MDPM weights file"),
        ('{"format": "convoy-detector"}', "format 'convoy-mdpm' expected"),
        ('{"format": "convoy-mdpm", "version": 9}', "version 9"),
        (
            '{"format": "convoy-mdpm", "version": 1, "settings": {"windw": 3}, "colour": {"bins": [1, 1, 1], "posterior": [0.5]}}',
            "unknown key settings.windw",
        ),
        (
            '{"format": "convoy-mdpm", "version": 1, "colour": {"bins": [2, 1, 1], "posterior": [0.5]}}',
            "bad MDPM weights",
        ),
        ('{"format": "convoy-mdpm", "version": 1, "colour": {"bins": [1, 1, 1], "posterior": [7]}}', r"in \[0, 1\]"),
    ],
)
def test_a_bad_weights_file_is_refused_naming_it(tmp_path, content, message):
    p = tmp_path / "mdpm.json"
    p.write_text(content)
    with pytest.raises(WeightsError, match=message) as e:
        create(DetectorSettings(name="mdpm", weights=str(p)), tmp_path)
    assert str(p) in str(e.value)
    with pytest.raises(WeightsError, match="not found"):
        create(DetectorSettings(name="mdpm", weights=str(tmp_path / "missing.json")), tmp_path)


def test_save_refuses_settings_that_would_not_load(tmp_path):
    colour = ColourModel(np.full((2, 2, 2), 0.5, np.float32))
    with pytest.raises(Exception, match="min_amplitude"):
        save_mdpm(tmp_path / "m.json", colour, {"min_amplitude": -1})
    assert not (tmp_path / "m.json").exists()


def test_the_shipped_weights_are_the_default(tmp_path):
    det = create(DetectorSettings(name="mdpm"), tmp_path)
    settings, _colour, meta = load_mdpm(det.weights_path)
    assert det.settings == settings and settings.mask == "learnt"
    assert "first-person" in meta["trained"]["data"]  # learnt on training sequences, not a test water
    blob = json.loads(det.weights_path.read_text())
    assert blob["format"] == "convoy-mdpm" and len(blob["colour"]["posterior"]) == math.prod(blob["colour"]["bins"])


def test_frames_without_sequences_or_robots_are_refused(tmp_path, frames):
    with pytest.raises(DatasetError, match="sequences"):
        fit_mdpm([Sample(s.image, s.boxes) for s in frames], tmp_path / "m.json", log=lambda m: None)
    with pytest.raises(DatasetError, match="robot in view"):
        fit_colour([Sample(s.image, ()) for s in frames])


def test_cli_fits_on_a_first_person_set_and_refuses_one_without_sequences(tmp_path):
    fp = tmp_path / "fp"
    generate("first-person", 40, 3, fp, sequence_length=20)
    out = tmp_path / "mdpm.json"
    r = run_convoy(
        "train",
        "--model",
        "mdpm",
        "--data",
        str(fp),
        "--limit",
        "20",
        "--sequences",
        "1",
        "--out",
        str(out),
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["settings"]["mask"] == "learnt" and load_mdpm(out)[0].mask == "learnt"
    assert len(read_dataset(fp)) == 40
    tp = tmp_path / "tp"
    generate("third-person", 4, 3, tp, scene_size=4)
    r = run_convoy("train", "--model", "mdpm", "--data", str(tp), "--out", str(tmp_path / "x.json"), timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "sequences" in r.stderr
