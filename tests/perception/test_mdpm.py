"""MDPM on a synthetic flapping pattern: found in band, at any frame rate; silent otherwise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from convoy.perception.mdpm import MDPMDetector, MDPMSettings
from convoy.perception.model_free import ModelFreeTracker
from convoy.settings import ConfigError, build
from convoy.types import Box

FLIPPER = Box.from_xyxy(200 / 320, 87 / 240, 250 / 320, 153 / 240)  # where the bar swings


def frames(freq: float, fps: float, n: int, seed: int = 0):
    """A noisy static background with a bright bar swinging up and down at ``freq`` Hz."""
    rng = np.random.default_rng(seed)
    bg = rng.integers(40, 90, (240, 320, 3)).astype(np.uint8)
    for k in range(n):
        t = k / fps
        img = bg.copy()
        if freq > 0:
            y = int(120 + 25 * math.sin(2 * math.pi * freq * t))
            img[y - 8 : y + 8, 200:250] = 220
        noise = rng.integers(-5, 6, img.shape)
        yield np.clip(img.astype(int) + noise, 0, 255).astype(np.uint8), 100.0 + t


def run(freq: float, fps: float, window: int, n: int = 60):
    det = MDPMDetector(MDPMSettings(window=window))
    return [det.detect(img, t) for img, t in frames(freq, fps, n)]


@pytest.mark.parametrize(("freq", "fps", "window"), [(1.5, 15, 15), (2.5, 15, 15), (1.5, 30, 30), (1.5, 10, 10)])
def test_flapping_in_band_is_found_where_it_flaps(freq: float, fps: float, window: int) -> None:
    out = run(freq, fps, window)
    assert all(not d for d in out[: window - 1]), "nothing before the window is full"
    late = [d for d in out[window + 5 :] if d]
    assert len(late) >= 0.8 * len(out[window + 5 :])
    for d in late:
        cx, cy = d[0].box.cx, d[0].box.cy
        assert FLIPPER.cx - 0.1 < cx < FLIPPER.cx + 0.1 and FLIPPER.cy - 0.15 < cy < FLIPPER.cy + 0.15
        assert d[0].box.iou(FLIPPER) > 0.05 and 0.5 <= d[0].confidence <= 1.0


@pytest.mark.parametrize(("freq", "fps", "window"), [(0.0, 15, 15), (0.0, 30, 30), (6.0, 30, 30)])
def test_no_detection_without_in_band_motion(freq: float, fps: float, window: int) -> None:
    # (Motion slower than the band is not rejected by a 1 s window: its leakage fills the 1 Hz bin.)
    assert not any(run(freq, fps, window))


def test_band_bins_follow_the_real_frame_interval() -> None:
    det = MDPMDetector(MDPMSettings(window=20, band_hz=(1.0, 3.0), fps=15))
    img = np.zeros((240, 320, 3), np.uint8)
    for k in range(20):
        det.detect(img, k / 20)  # 20 fps timestamps: bins are 1 Hz apart
    bins, dt = det.band_bins()
    assert dt == pytest.approx(0.05) and list(bins) == [1, 2, 3]


def test_frames_must_come_in_time_order() -> None:
    det = MDPMDetector()
    img = np.zeros((240, 320, 3), np.uint8)
    det.detect(img, 1.0)
    with pytest.raises(ValueError, match="time order"):
        det.detect(img, 1.0)


def test_settings_are_validated() -> None:
    with pytest.raises(ConfigError, match="band_hz must be"):
        build(MDPMSettings, {"band_hz": [3.0, 1.0]}, source="x.toml", prefix="mdpm")


def test_model_free_tracker_follows_a_textured_patch() -> None:
    rng = np.random.default_rng(0)
    import cv2

    bg = cv2.GaussianBlur(rng.integers(0, 255, (240, 320, 3)).astype(np.uint8), (0, 0), 3)
    tex = rng.integers(0, 255, (40, 60, 3)).astype(np.uint8)

    def image(k: int) -> tuple[np.ndarray, Box]:
        img = bg.copy()
        x, y = 80 + 2 * k, 100 + k
        img[y : y + 40, x : x + 60] = tex
        return img, Box.from_xyxy(x / 320, y / 240, (x + 60) / 320, (y + 40) / 240)

    mf = ModelFreeTracker()
    assert mf.detect(image(0)[0], 0.0) == []  # not initialised
    assert mf.init(*image(0))
    for k in range(1, 20):
        img, truth = image(k)
        dets = mf.detect(img, k / 15)
    assert dets and dets[0].box.iou(truth) > 0.6
