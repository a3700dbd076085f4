"""The paper's track definition and the per-follower summary of ``convoy sim``."""

from __future__ import annotations

import pytest

from convoy.eval.convoy import FollowerStats


def feed(stats: FollowerStats, pattern: list[tuple[float, float, bool, float | None]]) -> None:
    for t0, t1, in_view, iou in pattern:
        t = t0
        while t < t1 - 1e-9:
            stats.add(t, in_view, iou, 1.8, 0.1)
            t += 0.1


@pytest.mark.parametrize(
    ("pattern", "tracks", "mean"),
    [
        ([(0, 10, True, 0.8)], 1, 9.9),
        ([(0, 5, True, 0.8), (5, 7.5, True, None), (7.5, 10, True, 0.8)], 1, 9.9),  # 2.5 s miss: same track
        ([(0, 5, True, 0.8), (5, 9, True, 0.2), (9, 10, True, 0.8)], 2, (4.9 + 0.9) / 2),  # 4 s of IoU < 0.5
        ([(0, 3, False, None)], 0, 0.0),
    ],
)
def test_tracks_are_true_positive_runs_with_at_most_3_s_interruptions(pattern, tracks: int, mean: float) -> None:
    s = FollowerStats("aqua-1")
    feed(s, pattern)
    out = s.summary()
    assert out["tracks"] == tracks and out["mean_track_s"] == pytest.approx(mean, abs=1e-6)


def test_in_view_fraction_and_longest_gap() -> None:
    s = FollowerStats("aqua-1")
    feed(s, [(0, 6, True, 0.9), (6, 8, False, None), (8, 10, True, 0.9)])
    out = s.summary()
    assert out["in_view"] == pytest.approx(0.8, abs=0.01)
    assert out["max_gap_s"] == pytest.approx(2.0, abs=1e-6)  # last seen at 5.9 s, still out at 7.9 s
    assert out["mean_distance_m"] == pytest.approx(1.8) and out["area_error_rms"] == pytest.approx(0.1)
    assert set(out) >= {"id", "in_view", "max_gap_s", "mean_track_s", "tracks", "mean_distance_m", "area_error_rms"}


def test_the_closest_approach_to_the_robot_ahead_is_reported() -> None:
    s = FollowerStats("aqua-1")
    assert s.summary()["min_distance_m"] is None
    for t, d in enumerate((2.0, 1.1, 0.04, float("nan"), 1.9)):
        s.add(t / 15, True, 0.9, d, 0.0)
    assert s.summary()["min_distance_m"] == pytest.approx(0.04)  # ran into it; NaN ranges are skipped


def test_time_order_is_enforced() -> None:
    s = FollowerStats("aqua-1")
    s.add(1.0, True, 0.9, 1.0, 0.0)
    with pytest.raises(ValueError, match="time order"):
        s.add(0.5, True, 0.9, 1.0, 0.0)
