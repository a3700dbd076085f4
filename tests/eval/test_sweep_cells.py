"""The sweep's own logic: grids, plans, cell ids, the results file, the targets, aggregation."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest

from convoy.eval import provenance, sweep
from convoy.eval.sweep import (
    SEED,
    Cell,
    Plan,
    Results,
    aggregate,
    axes_pairs,
    fingerprint,
    held,
    load_plan,
    parse_grid,
    split_values,
    table,
)
from convoy.settings import ConfigError
from tests.conftest import ROOT

DEMO = ROOT / "topology" / "demo.toml"


def test_values_split_on_commas_outside_brackets_and_quotes() -> None:
    assert split_values("IB,5C") == ["IB", "5C"]
    assert split_values("[0.3, 0, 0],[0,0,0]") == ["[0.3, 0, 0]", "[0,0,0]"]
    assert split_values('"a,b",c') == ['"a,b"', "c"]


@pytest.mark.parametrize(
    "text", ["simulation.water", "=IB,5C", "simulation.water=", "simulation.water=IB,,5C", "k=a,a"]
)
def test_a_malformed_grid_is_a_config_error_naming_it(text: str) -> None:
    with pytest.raises(ConfigError, match="--grid"):
        parse_grid(text)


def test_cells_are_the_product_of_each_block_times_the_seeds_with_stable_ids() -> None:
    plan = Plan(DEMO, ((parse_grid("simulation.water=IB,5C"), parse_grid("robots.camera.rate_hz=7,15")),), seeds=2)
    cells = plan.cells()
    assert len(cells) == 8 and len({c.id for c in cells}) == 8
    assert {c.seed for c in cells} == {1000, 1001}
    again = Plan(DEMO, ((parse_grid("robots.camera.rate_hz=7,15"), parse_grid("simulation.water=IB,5C")),), seeds=2)
    assert {c.id for c in again.cells()} == {c.id for c in cells}  # the id is the overrides, not their order
    longer = Plan(DEMO, plan.blocks, seeds=2, duration_s=60.0)
    assert not {c.id for c in longer.cells()} & {c.id for c in cells}


def test_the_plan_is_checked_value_by_value_before_anything_runs() -> None:
    Plan(DEMO, ((parse_grid("simulation.water=IB,5C"),),)).check()
    with pytest.raises(ConfigError, match="grid simulation.water=XX: .*simulation.water must be one of"):
        Plan(DEMO, ((parse_grid("simulation.water=IB,XX"),),)).check()
    with pytest.raises(ConfigError, match="grid simulation.nonsense=1"):
        Plan(DEMO, ((parse_grid("simulation.nonsense=1"),),)).check()


def test_the_shipped_plans_cover_the_map(tmp_path: Path) -> None:
    plan = load_plan(ROOT / "sweeps" / "robustness.toml")
    plan.check()
    cells = plan.cells()
    assert len(cells) >= 48 and plan.seeds >= 2 and plan.duration_s == 300
    seen = {}
    for c in cells:
        for k, v in c.factors:
            seen.setdefault(k, set()).add(v)
    assert seen["simulation.water"] == {"I", "IA", "IB", "II", "III", "1C", "3C", "5C", "7C", "9C"}
    assert seen["robots.body.appearance"] == {"aqua-red", "aqua-yellow", "aqua-grey", "aqua-sensor-pack", "mixed"}
    assert seen["current"] == {"none", "line-5", "strong"} and seen["robots.camera.rate_hz"] == {"7", "15"}
    assert seen["simulation.background"] == {"seafloor", "reef", "open", "surface"}
    quick = load_plan(ROOT / "sweeps" / "quick.toml")
    quick.check()
    assert len(quick.cells()) <= 4 and quick.duration_s <= 60


def test_a_plan_file_with_a_bad_value_table_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(f'topology = "{DEMO}"\n[[block]]\nfleet = [{{ name = "x" }}]\n')
    with pytest.raises(ConfigError, match="bad.toml: factor 'fleet'"):
        load_plan(bad)
    bad.write_text(f'topology = "{DEMO}"\nblocks = 1\n')
    with pytest.raises(ConfigError, match="unknown key 'blocks'"):
        load_plan(bad)


def _record(cell: Cell, in_view: float = 1.0, gap: float = 0.0, track: float = 300.0) -> dict:
    followers = [{"id": "aqua-1", "in_view": in_view, "max_gap_s": gap, "mean_track_s": track}]
    ok, reasons = held({"followers": followers}, cell.duration_s)
    return {**cell.describe(), "status": "ok", "held": ok, "reasons": reasons, "followers": followers, "wall_s": 1.0}


def test_the_results_file_resumes_and_drops_a_torn_last_line(tmp_path: Path) -> None:
    cells = Plan(DEMO, ((parse_grid("simulation.water=IB,5C,III"),),)).cells()
    path = tmp_path / "cells.jsonl"
    res = Results(path)
    res.add(_record(cells[0]))
    res.add(_record(cells[1]))
    with path.open("a") as fh:
        fh.write(json.dumps(_record(cells[2]))[:40])  # killed while writing the third
    again = Results(path)
    assert [c.id for c in again.missing(cells)] == [cells[2].id]
    assert path.read_text().count("\n") == 2 and path.read_text().endswith("\n")


def test_a_failed_cell_runs_again_on_restart_and_its_new_record_counts(tmp_path: Path) -> None:
    """A cell whose Ray node died is recorded as failed; the same command runs it again."""
    cells = Plan(DEMO, ((parse_grid("simulation.water=IB,5C"),),)).cells()
    path = tmp_path / "cells.jsonl"
    res = Results(path)
    res.add(_record(cells[0]))
    res.add({**cells[1].describe(), "status": "failed", "error": "NodeDiedError: the node is dead", "wall_s": 0.0})
    assert [c.id for c in Results(path).missing(cells)] == [cells[1].id]
    res.add(_record(cells[1]))
    again = Results(path)
    assert again.missing(cells) == [] and again.records[cells[1].id]["status"] == "ok"


def test_a_result_of_other_code_settings_or_weights_is_run_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The fingerprint follows the robot files and the weights the followers load; a record made
    under another fingerprint is not reused, and one made under this one is."""
    shutil.copytree(ROOT / "topology", tmp_path / "topology")
    shutil.copytree(ROOT / "robots", tmp_path / "robots", ignore=shutil.ignore_patterns("*.png"))
    topo = tmp_path / "topology" / "demo.toml"
    cells = Plan(topo, ((parse_grid("simulation.water=IB,5C"),),)).cells()
    before = [fingerprint(topo, c) for c in cells]
    assert before == [fingerprint(topo, c) for c in cells] and before[0] != before[1]
    res = Results(tmp_path / "cells.jsonl", dict(zip([c.id for c in cells], before, strict=True)))
    res.add(_record(cells[0]))
    res.add(_record(cells[1]))
    assert res.missing(cells) == [] and res.records[cells[0].id]["fingerprint"] == before[0]
    robot = tmp_path / "robots" / "aqua-2.toml"
    robot.write_text(robot.read_text().replace("drop_after_s = 2.0", "drop_after_s = 1.5"))
    after_robot = [fingerprint(topo, c) for c in cells]
    assert all(a != b for a, b in zip(before, after_robot, strict=True))
    weights = tmp_path / "robots" / "weights" / "wide_yolo.pt"  # the robots' detector
    weights.write_bytes(weights.read_bytes() + b"\0")
    assert fingerprint(topo, cells[0]) not in (before[0], after_robot[0])
    again = Results(tmp_path / "cells.jsonl", {c.id: fingerprint(topo, c) for c in cells})
    assert again.missing(cells) == cells  # both records are stale now
    now = fingerprint(topo, cells[0])
    monkeypatch.setattr(sweep, "code_digest", lambda: "other code")
    assert fingerprint(topo, cells[0]) != now


def test_held_applies_every_target_per_follower() -> None:
    cell = Cell((("w", "IB"),), (), 1000, 300.0)
    assert held({"followers": [{"id": "a", "in_view": 0.96, "max_gap_s": 3.0, "mean_track_s": 120}]}, 300.0)[0]
    ok, why = held({"followers": [{"id": "a", "in_view": 0.94, "max_gap_s": 3.5, "mean_track_s": 100}]}, 300.0)
    assert not ok and why == ["a in view 94.0%", "a gap 3.5 s", "a mean track 100 s"]
    assert held({"followers": [{"id": "a", "in_view": 1, "max_gap_s": 0, "mean_track_s": 50}]}, 60.0)[0]  # 80% of 60 s
    assert not _record(cell, track=119.0)["held"]


def test_a_follower_that_runs_into_the_robot_ahead_does_not_hold() -> None:
    fine = {"id": "a", "in_view": 1.0, "max_gap_s": 0.0, "mean_track_s": 300.0}
    assert held({"followers": [dict(fine, min_distance_m=0.66)]}, 300.0) == (True, [])
    ok, why = held({"followers": [dict(fine, min_distance_m=0.357)]}, 300.0)
    assert not ok and why == ["a ran into the robot ahead (0.36 m)"]
    assert held({"followers": [dict(fine, min_distance_m=None)]}, 300.0)[0]  # older results: three targets
    assert held({"followers": [fine]}, 300.0)[0]


def test_aggregate_takes_the_worst_over_other_factors_and_seeds() -> None:
    grid = Plan(DEMO, ((parse_grid("a=1,2"), parse_grid("b=x,y")),), seeds=2)
    records = []
    for c in grid.cells():
        f = dict(c.factors)
        records.append(_record(c, in_view=0.5 if (f["a"], f["b"], c.seed) == ("2", "y", 1001) else 1.0))
    failed = dict(records[0], status="failed", error="boom")
    agg = aggregate([failed, *records[1:]], "a", "b")
    assert agg["a_values"] == ["1", "2"] and agg["b_values"] == ["x", "y"]
    assert agg["grids"]["in_view"] == [[1.0, 1.0], [1.0, 0.5]]
    assert agg["grids"]["held"][1][1] == 0.5 and agg["grids"]["held"][0][0] == 0.5  # the failed cell counts as not held
    rows = table([failed], ["a", "b"])
    assert rows[0]["status"] == "failed" and rows[0]["why"] == "boom" and math.isnan(rows[0]["in_view"])


def test_a_factor_alone_in_its_block_is_drawn_against_the_seed() -> None:
    """A block of one factor (the standard map's water and appearance blocks) gets a heatmap of its
    values by seed, so a cell that broke shows in a picture, not only in the table."""
    plan = Plan(DEMO, ((parse_grid("w=I,9C"),), (parse_grid("a=1,2"), parse_grid("b=x,y"))), seeds=2)
    assert axes_pairs(plan) == [("w", SEED), ("a", "b")]
    records = [
        _record(c, in_view=0.3 if (dict(c.factors).get("w"), c.seed) == ("9C", 1001) else 1.0) for c in plan.cells()
    ]
    agg = aggregate(records[::-1], "w", SEED)  # seeds in order whatever order the cells finished in
    assert agg["a_values"] == ["9C", "I"] and agg["b_values"] == ["1000", "1001"]
    assert agg["grids"]["in_view"] == [[1.0, 0.3], [1.0, 1.0]]
    assert agg["grids"]["held"] == [[1.0, 0.0], [1.0, 1.0]]


def test_contrast_at_range_falls_with_turbidity_and_range() -> None:
    from convoy.sim.contrast import contrast_at_range
    from convoy.sim.water import Water

    clear = contrast_at_range(Water.of_type("IB"), "aqua-yellow", 1.75)
    murky = contrast_at_range(Water.of_type("9C"), "aqua-yellow", 1.75)
    assert clear > 0.5 and 0.0 < murky < 0.2 and murky < clear
    assert contrast_at_range(Water.of_type("III"), "aqua-yellow", 3.0) < contrast_at_range(
        Water.of_type("III"), "aqua-yellow", 1.0
    )
    assert contrast_at_range(Water.of_type("9C"), "aqua-yellow", 3.0) == 0.0  # beyond the water's visibility
    with pytest.raises(ValueError, match="range_m must be > 0"):
        contrast_at_range(Water.of_type("IB"), "aqua-yellow", 0.0)


def test_a_broken_cell_is_beyond_physics_only_below_the_contrast_floor() -> None:
    from convoy.eval.sweep import status_of, summary

    base = {"status": "ok", "held": False, "factors": {}, "seed": 1}
    assert status_of({**base, "beyond_physics": True}) == "beyond physics"
    assert status_of({**base, "beyond_physics": False}) == "broke"
    assert status_of({**base, "held": True}) == "held" and status_of({"status": "failed"}) == "failed"
    s = summary([{**base, "beyond_physics": True}, {**base, "held": True}, {**base, "held": True}])
    assert s["beyond_physics"] == 1 and s["held"] == 2 and s["held_of_allowed"] == 1.0


def test_empty_views_are_robot_free_frames_of_the_water_with_the_cameras_effects() -> None:
    import numpy as np

    from convoy.sim.contrast import empty_views
    from convoy.sim.water import Water

    views = empty_views(Water.of_type("7C"), 3, seed=4)
    again = empty_views(Water.of_type("7C"), 3, seed=4)
    assert len(views) == 3 and views[0].shape == (240, 320, 3) and views[0].dtype == np.uint8
    assert all(np.array_equal(a, b) for a, b in zip(views, again, strict=True))
    assert not np.array_equal(views[0], views[1])  # sensor noise and marine snow move frame to frame
    with pytest.raises(ValueError, match="n must be ≥ 1"):
        empty_views(Water.of_type("7C"), 0)


def test_phantoms_are_each_followers_detector_on_empty_water_and_explain_a_break() -> None:
    from convoy.config import load_topology
    from convoy.eval.sweep import following_phantoms, phantom_reason
    from convoy.perception.models.weights import read_weights

    topo = load_topology(DEMO, ["simulation.water=9C"])
    phantoms = following_phantoms(topo, seed=3)
    assert list(phantoms) == [r.id for r in topo.robots[1:]]
    stored = read_weights(ROOT / "robots" / "weights" / "wide_yolo.pt")["meta"]["threshold"]
    for share, top, threshold in phantoms.values():
        assert share in {k / 8 for k in range(9)} and 0.0 <= top <= 1.0  # eight robot-free frames
        # the robots' WideYOLO weights' stored floor, rounded to 3 places
        assert threshold == pytest.approx(stored, abs=5e-4)
        assert (share > 0) == (top >= threshold)
    other = following_phantoms(load_topology(DEMO, ["robots.detector.name=mdpm"]), seed=3)
    assert set(other.values()) == {None}  # no confidence threshold to compare with

    record = {"status": "ok", "held": False, "factors": {}, "seed": 1, "reasons": ["aqua-2 in view 10.0%"]}
    record["phantom"] = {"aqua-1": [0.125, 0.2, 0.14], "aqua-2": [0.75, 0.55, 0.14]}
    why = "aqua-2's detector fires on 75% of robot-free frames of this water (up to 0.55)"
    assert phantom_reason(record) == why
    assert table([record], [])[0]["why"] == why + "; aqua-2 in view 10.0%"
    calm = {**record, "phantom": {"aqua-1": [0.375, 0.2, 0.14], "aqua-2": None}}  # now and then: the threshold's 5%
    assert phantom_reason(calm) is None and table([calm], [])[0]["why"] == "aqua-2 in view 10.0%"
    assert table([{**record, "held": True, "reasons": []}], [])[0]["why"] == ""  # a held cell needs no reason


def test_the_code_digest_covers_what_a_cell_runs_and_not_the_command_line(tmp_path: Path) -> None:
    package = tmp_path / "convoy"
    shutil.copytree(provenance.PACKAGE, package, ignore=shutil.ignore_patterns("__pycache__", "_shipped"))
    before = provenance.code_digest(package)
    (package / "cli" / "sweep.py").write_text((package / "cli" / "sweep.py").read_text() + "\n# a comment\n")
    (package / "shore" / "station.py").write_text((package / "shore" / "station.py").read_text() + "\n")
    assert provenance.code_digest.__wrapped__(package) == before
    (package / "sim" / "water.py").write_text((package / "sim" / "water.py").read_text() + "\n")
    assert provenance.code_digest.__wrapped__(package) != before
