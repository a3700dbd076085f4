"""Augmentation moves the boxes with the pixels."""

from __future__ import annotations

import numpy as np
import pytest

from convoy.train.augment import NONE, AugmentSettings, augment
from convoy.types import Box


def _white_box_bounds(img: np.ndarray) -> tuple[float, float, float, float]:
    ys, xs = np.nonzero(img[..., 2] > 200)
    h, w = img.shape[:2]
    return xs.min() / w, ys.min() / h, (xs.max() + 1) / w, (ys.max() + 1) / h


@pytest.mark.parametrize("seed", range(6))
def test_box_follows_crop_flip_and_resize(seed):
    img = np.zeros((120, 160, 3), np.uint8)
    img[30:70, 40:100] = 255
    box = Box.from_xyxy(40 / 160, 30 / 120, 100 / 160, 70 / 120)
    s = AugmentSettings(jitter=0.2, flip=True, hue=0.0, saturation=1.0, exposure=1.0)
    out, boxes = augment(img, (box,), (208, 208), np.random.default_rng(seed), s)
    assert out.shape == (208, 208, 3)
    (b,) = boxes
    x0, y0, x1, y1 = _white_box_bounds(out)
    assert b.xyxy() == pytest.approx((x0, y0, x1, y1), abs=2.5 / 208)


def test_no_augmentation_is_a_plain_resize():
    img = np.random.default_rng(0).integers(0, 255, (50, 80, 3), dtype=np.uint8)
    out, boxes = augment(img, (Box(0.5, 0.5, 0.2, 0.2),), (80, 50), np.random.default_rng(0), NONE)
    assert np.array_equal(out, img)
    (b,) = boxes
    assert (b.cx, b.cy, b.w, b.h) == pytest.approx((0.5, 0.5, 0.2, 0.2))


def test_box_cut_off_by_the_crop_is_dropped():
    img = np.zeros((100, 100, 3), np.uint8)
    s = AugmentSettings(jitter=0.0, flip=False, hue=0.0, saturation=1.0, exposure=1.0, min_side_px=2.0)
    _, boxes = augment(img, (Box(0.5, 0.5, 0.001, 0.001),), (100, 100), np.random.default_rng(0), s)
    assert boxes == ()


def test_extra_water_darkens_and_tints_but_keeps_shape_and_boxes():
    from convoy.train.augment import add_water

    img = np.full((60, 80, 3), 200, np.uint8)
    box = Box(0.5, 0.5, 0.25, 0.25)
    plain, b0 = augment(img, (box,), (80, 60), np.random.default_rng(3), NONE)
    wet = AugmentSettings(jitter=0.0, flip=False, hue=0.0, saturation=1.0, exposure=1.0, water=1.0)
    out, b1 = augment(img, (box,), (80, 60), np.random.default_rng(3), wet)
    assert out.shape == plain.shape and out.dtype == np.uint8
    assert b1 == b0  # only the pixels change
    assert not np.array_equal(out, plain)
    means = np.array([add_water(img, np.random.default_rng(s)).reshape(-1, 3).mean(0) for s in range(50)])
    assert means.mean() < 200  # darker on average (less light, veiling colour below white)
    assert (means[:, 0] > means[:, 2]).mean() > 0.6  # mostly blue-green: red is attenuated most
    assert len({tuple(np.round(m)) for m in means}) > 40  # a different water each draw


def test_water_probability_zero_draws_nothing_extra():
    img = np.random.default_rng(1).integers(0, 255, (40, 40, 3), dtype=np.uint8)
    a = augment(img, (), (40, 40), np.random.default_rng(7), AugmentSettings())
    b = augment(img, (), (40, 40), np.random.default_rng(7), AugmentSettings(water=0.0))
    assert np.array_equal(a[0], b[0])  # runs without it reproduce exactly


def test_water_probability_out_of_range_is_refused():
    with pytest.raises(ValueError, match="water"):
        AugmentSettings(water=1.5)
