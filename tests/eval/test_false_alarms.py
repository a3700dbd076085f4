"""Bounding false alarms on robot-free water: ``convoy eval --robot-free DIR --max-fire-rate R``."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from convoy.cli.main import main
from convoy.data.generate import TRAIN, generate
from convoy.eval.metrics import false_alarm_threshold
from convoy.perception.models.weights import read_weights
from convoy.types import Box, Detection

ROOT = Path(__file__).resolve().parents[2]


def _free(*confidences: float | None) -> list:
    return [(None, None if c is None else Detection(Box(0.5, 0.5, 0.1, 0.1), c)) for c in confidences]


@pytest.mark.parametrize(
    "confidences, rate, fired_at_most",
    [
        ((0.9, 0.5, 0.3, None, None), 0.2, 1),  # one of five may fire: just above 0.5
        ((0.9, 0.5, 0.3, None, None), 0.0, 0),  # none may: just above 0.9
        ((0.9, 0.5, 0.3, None, None), 0.6, 3),  # three may, and only three ever fire: no bound
        ((0.5, 0.5, 0.5, 0.1), 0.5, 2),  # a tie at the limit: all three tied stay below it
    ],
)
def test_the_lowest_threshold_that_keeps_false_alarms_within_the_rate(confidences, rate, fired_at_most):
    frames = _free(*confidences)
    t, allowed = false_alarm_threshold(frames, rate)
    assert allowed == fired_at_most
    fired = sum(1 for c in confidences if c is not None and c >= t)
    assert fired <= allowed
    lower = [c for c in confidences if c is not None and c < t]
    if lower:  # nothing lower than t would do: the next confidence down would be one too many
        assert sum(1 for c in confidences if c is not None and c >= max(lower)) > allowed
    else:
        assert t == 0.0
    with pytest.raises(ValueError, match="robot-free frames only"):
        false_alarm_threshold([(Box(0.5, 0.5, 0.1, 0.1), None)], 0.1)


@pytest.fixture(scope="module")
def sets(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("fa")
    generate("third-person", 12, 21, root / "with", scene_size=6)
    generate("third-person", 12, 22, root / "free", replace(TRAIN, negatives=1.0), scene_size=6)
    return root / "with", root / "free"


def test_eval_raises_the_threshold_until_robot_free_frames_stay_quiet(tmp_path, sets, capsys):
    with_robot, free = sets
    pt = tmp_path / "w.pt"
    shutil.copy(ROOT / "robots" / "weights" / "wide_yolo.pt", pt)
    base = ["eval", "--detector", "wide_yolo", "--weights", str(pt), "--data", str(with_robot), "--format", "json"]
    assert main([*base, "--robot-free", str(free), "--max-fire-rate", "1"]) == 0
    loose = json.loads(capsys.readouterr().out)
    assert main([*base, "--robot-free", str(free), "--max-fire-rate", "0", "--store-threshold"]) == 0
    tight = json.loads(capsys.readouterr().out)
    assert loose["robot_free"]["frames"] == tight["robot_free"]["frames"] == 12
    assert tight["robot_free"]["allowed"] == tight["robot_free"]["fired"] == 0
    assert tight["threshold"] >= loose["threshold"]
    meta = read_weights(pt)["meta"]
    assert meta["threshold"] == pytest.approx(tight["threshold"], abs=1e-6)
    assert "raised until at most 0 of 12 robot-free frames fire" in meta["threshold_source"]["rule"]


def test_eval_refuses_a_robot_free_set_with_robots_and_half_the_option_pair(sets, capsys):
    with_robot, free = sets
    base = ["eval", "--detector", "wide_yolo", "--data", str(with_robot)]
    assert main([*base, "--robot-free", str(with_robot), "--max-fire-rate", "0.1"]) == 2
    err = capsys.readouterr().err
    assert f"{with_robot}: " in err and " of 12 frames have a robot; --robot-free takes robot-free sets" in err
    assert main([*base, "--robot-free", str(free)]) == 2
    assert "--robot-free and --max-fire-rate go together" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main([*base, "--robot-free", str(free), "--max-fire-rate", "1.5"])
    assert exc.value.code == 2 and "expected a share in [0, 1], got '1.5'" in capsys.readouterr().err


def test_bench_accuracy_takes_the_robot_free_options_only_together_and_refuses_a_missing_set(tmp_path, sets, capsys):
    _, free = sets
    assert main(["bench", "accuracy", "--robot-free", str(free), "--cache", str(tmp_path)]) == 2
    assert "--robot-free and --max-fire-rate go together" in capsys.readouterr().err
    missing = tmp_path / "nowhere"
    args = ["bench", "accuracy", "--robot-free", str(missing), "--max-fire-rate", "0.1", "--cache", str(tmp_path)]
    assert main(args) == 2  # refused before anything is rendered
    err = capsys.readouterr().err
    assert f"{missing}: no such file or directory" in err and len(err.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())
