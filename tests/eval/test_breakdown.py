"""Per-condition and per-size breakdown of the figures."""

from __future__ import annotations

from pathlib import Path

import pytest

from convoy.data.sample import Sample
from convoy.eval.detection import breakdown
from convoy.types import Box, Detection

BIG = Box(0.5, 0.5, 0.5, 0.5)  # 25% of the image
SMALL = Box(0.5, 0.5, 0.05, 0.1)  # 0.5%


def test_groups_by_sequence_condition_and_box_area():
    samples = [
        Sample(Path(f"{i}.jpg"), (b,) if b else (), seq, i)
        for i, (b, seq) in enumerate([(BIG, "a"), (SMALL, "a"), (None, "b"), (SMALL, "b")])
    ]
    frames = [(BIG, Detection(BIG, 0.9)), (SMALL, None), (None, Detection(SMALL, 0.8)), (SMALL, Detection(SMALL, 0.7))]
    out = breakdown(samples, frames, 0.5, {"a": {"water": "III"}, "b": {"water": "5C"}})
    assert out["water=III"]["recall"] == pytest.approx(0.5) and out["water=III"]["fn"] == 1
    assert out["water=5C"]["fp"] == 1 and out["water=5C"]["precision"] == pytest.approx(0.5)
    assert out["area>20%"]["frames"] == 1 and out["area<1%"]["frames"] == 2 and out["area<1%"]["recall"] == 0.5
    assert "area 1-5%" not in out
