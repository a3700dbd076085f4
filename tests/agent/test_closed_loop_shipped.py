"""The shipped detector in the closed loop: a five-robot convoy stays together (the acceptance test for new weights).

Good first-person scores are not enough: a candidate that scored well offline once split the
convoy at 128 s in ``convoy sim --topology topology/line-5.toml`` (see the model card). These run
the same agent cores as ``convoy agent`` in lockstep with the robots' own detector (WideYOLO since
badf944, ``robots/aqua-*.toml``).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from convoy.config import load_topology
from convoy.eval.simulate import simulate
from convoy.perception.detector import REPO_WEIGHTS
from convoy.sim.settings import APPEARANCES, BodySettings

pytestmark = pytest.mark.skipif(not (REPO_WEIGHTS / "wide_yolo.pt").is_file(), reason="no shipped WideYOLO")

TOPOLOGY = Path(__file__).resolve().parents[2] / "topology"
LINE5 = TOPOLOGY / "line-5.toml"
# line-5's robots keep the default look, so test_line5_convoy_holds_for_600_s is that fleet's run.
OTHER_LOOKS = tuple(a for a in APPEARANCES if a != BodySettings().appearance)
WORKERS = min(4, os.cpu_count() or 1)
"""Frame workers for the long runs (the figures are the same with any number, tests/agent/test_pool.py)."""


def _check(summary: dict, min_track_s: float) -> None:
    for f in summary["followers"]:
        assert f["in_view"] >= 0.95, f
        assert f["max_gap_s"] <= 3.0, f
        assert f["mean_track_s"] >= min_track_s, f
        assert 1.5 <= f["mean_distance_m"] <= 2.5, f
        assert f["min_distance_m"] >= 0.65, f  # never into the robot ahead (the sweep's contact rule)


@pytest.mark.slow  # the default suite's closed-loop check is the quick sweep (tests/cli/test_sweep.py)
def test_line5_convoy_holds_through_the_first_150_s():
    """Turns, a depth change, the figure eight's start, current: ~85 s of wall time on 2 cores."""
    s = simulate(load_topology(LINE5), 150.0, workers=WORKERS)
    assert [f["id"] for f in s["followers"]] == ["aqua-1", "aqua-2", "aqua-3", "aqua-4"]
    _check(s, min_track_s=100.0)


@pytest.mark.slow
def test_line5_convoy_holds_for_600_s():
    """The README's figure: every follower in view ≥ 95%, gaps ≤ 3 s, mean track ≥ 120 s."""
    _check(simulate(load_topology(LINE5), 600.0, workers=WORKERS), min_track_s=120.0)


@pytest.mark.slow
@pytest.mark.parametrize("appearance", OTHER_LOOKS)
def test_line5_convoy_of_one_appearance_holds_for_600_s(appearance):
    """Issue 10's closed-loop check: every robot of the fleet in one other look (~12 min of one core each)."""
    topology = load_topology(LINE5, [f"robots.body.appearance={appearance}"])
    _check(simulate(topology, 600.0, workers=WORKERS), min_track_s=120.0)


@pytest.mark.slow
def test_line10_convoy_holds_for_an_hour():
    """Ten robots for 3600 s (1.8 h of wall time here with two frame workers): in view ≥ 95%, no gap > 3 s."""
    s = simulate(load_topology(TOPOLOGY / "line-10.toml"), 3600.0, workers=WORKERS)
    assert [f["id"] for f in s["followers"]] == [f"aqua-{k}" for k in range(1, 10)]
    for f in s["followers"]:
        assert f["in_view"] >= 0.95, f
        assert f["max_gap_s"] <= 3.0, f
        assert f["min_distance_m"] >= 0.65, f
