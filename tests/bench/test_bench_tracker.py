"""The tracker bench's ceilings: predictors that see the true boxes, as no tracker can."""

from __future__ import annotations

from pathlib import Path

import pytest

from convoy.bench.tracker import CEILINGS, GAP_BINS, Scenario, _ceilings, evaluate
from convoy.perception.settings import TrackerSettings
from convoy.types import Box, Detection

FPS = 30.0


def _run(boxes: dict[int, Box], gap: range, drop_after_s: float = 2.0) -> dict[str, list[float]]:
    gaps = {f: len(gap) / FPS for f in gap}
    dets = {f: [Detection(b, 0.9)] for f, b in boxes.items() if f not in gaps}
    out: dict[str, list[float]] = {n: [] for n in CEILINGS}
    for name, _, iou in _ceilings(boxes, gaps, dets, FPS, drop_after_s):
        out[name].append(iou)
    return out


def test_a_target_at_rest_is_held_exactly() -> None:
    boxes = {f: Box(0.5, 0.5, 0.2, 0.2) for f in range(60)}
    out = _run(boxes, range(30, 45))
    assert out["true_last"] == pytest.approx([1.0] * 15)
    assert out["true_velocity"] == pytest.approx([1.0] * 15)


def test_a_steady_motion_is_followed_by_the_velocity_ceiling_only() -> None:
    boxes = {f: Box(0.2 + 0.005 * f, 0.5, 0.1, 0.1) for f in range(90)}
    out = _run(boxes, range(40, 70))
    assert out["true_velocity"] == pytest.approx([1.0] * 30)
    assert out["true_last"][-1] < 0.3  # 30 frames at 0.005 a frame: the held box is 1.5 widths behind


def test_nothing_is_reported_past_drop_after_s() -> None:
    boxes = {f: Box(0.5, 0.5, 0.2, 0.2) for f in range(120)}
    out = _run(boxes, range(30, 90), drop_after_s=1.0)  # a 2 s gap: a box for its first second only
    assert out["true_last"][:30] == pytest.approx([1.0] * 30)
    assert out["true_last"][30:] == out["true_velocity"][30:] == [0.0] * 30


def test_a_gap_outside_every_bin_is_left_out() -> None:
    boxes = {f: Box(0.5, 0.5, 0.2, 0.2) for f in range(60)}
    assert _run(boxes, range(30, 33)) == {n: [] for n in CEILINGS}  # 0.1 s: below the shortest bin


def test_every_gap_row_carries_the_ceilings(tmp_path: Path) -> None:
    path = tmp_path / "diver.txt"
    # one diver drifting right for 20 s (320x240 px boxes: frame id xmin ymin xmax ymax)
    path.write_text("".join(f"{f} 1 {40 + f * 0.2:.1f} 80 {120 + f * 0.2:.1f} 160\n" for f in range(600)))
    result = evaluate([path], {"hold": TrackerSettings(name="hold")}, Scenario(), seeds=(0,))
    assert [row["gap_s"] for row in result["gap_iou"]] == [f"{lo}-{hi}" for lo, hi in GAP_BINS]
    for row in result["gap_iou"]:
        assert set(CEILINGS) <= set(row)
        if row["frames"]:
            assert row["true_last"] >= row["hold"] - 0.05  # the true box is never much worse than a noisy one
            assert row["true_velocity"] >= row["true_last"]  # this diver moves steadily
    assert set(result["gap_iou_all_ceilings"]) == set(CEILINGS)
