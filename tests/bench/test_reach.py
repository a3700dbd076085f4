"""``convoy bench reach``: where a detector finds the robot ahead, and at what size, by range."""

from __future__ import annotations

import json

import pytest

from tests.conftest import run_convoy


def test_the_shipped_detector_finds_the_robot_ahead_at_convoy_range_and_reports_every_row() -> None:
    out = run_convoy(
        "bench", "reach", "--format", "json", "--waters", "IB", "--appearances", "aqua-yellow,aqua-red",
        "--ranges", "1.5,2.0", "--frames", "4", timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert [(r["appearance"], r["range_m"]) for r in rows] == [
        ("aqua-yellow", 1.5), ("aqua-yellow", 2.0), ("aqua-red", 1.5), ("aqua-red", 2.0)
    ]  # fmt: skip
    for r in rows:
        assert r["water"] == "IB" and r["frames"] == 4
        assert r["found"] == 1.0, r  # clear water at the convoy's spacing: every frame
        assert 0.8 <= r["width_ratio"] <= 1.2 and 0.05 < r["contrast"] < 2.0, r


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--waters", "XX"), "--waters must be one or more of"),
        (("--appearances", "aqua-blue"), "--appearances must be one or more of"),
        (("--ranges", "1,-2"), "--ranges must be > 0 m"),
        (("--ranges", "near"), "--ranges must be comma-separated numbers"),
        (("--frames", "0"), "--frames must be ≥ 1"),
        (("--weights", "no/such.onnx"), "no/such.onnx: detector.weights file not found"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(args, message) -> None:
    out = run_convoy("bench", "reach", *args, timeout=60)
    assert out.returncode == 2 and message in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
