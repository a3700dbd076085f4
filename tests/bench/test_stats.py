"""``convoy.bench.stats.percentile``: numpy's linear interpolation, NaN for no samples."""

from __future__ import annotations

import math

import pytest

from convoy.bench.stats import percentile


@pytest.mark.parametrize(
    ("values", "q", "expected"),
    [
        ([1.0, 2.0, 3.0, 4.0], 50, 2.5),
        ([1.0, 2.0, 3.0, 4.0], 0, 1.0),
        ([1.0, 2.0, 3.0, 4.0], 100, 4.0),
        ([4.0, 1.0, 3.0, 2.0], 99, 3.97),
        ([7.0], 99, 7.0),
    ],
)
def test_linear_interpolation(values: list[float], q: float, expected: float) -> None:
    assert percentile(values, q) == pytest.approx(expected)


def test_no_samples_is_nan() -> None:
    assert math.isnan(percentile([], 50))
