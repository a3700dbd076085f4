"""The accuracy protocol: a threshold fixed on validation, K unseen seeds, mean / worst / interval."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from convoy.data.generate import TRAIN, generate
from convoy.eval.detection import read_robot_free
from convoy.eval.protocol import (
    TEST_SEEDS,
    VALIDATION_SEED,
    SeedResult,
    first_person_set,
    score_protocol,
    summarise,
    t_interval,
)
from convoy.perception.detector import Detector
from convoy.types import Box, Detection
from tests.conftest import run_convoy


def test_the_test_seeds_are_many_and_apart_from_every_seed_used_before() -> None:
    used = {0, 1, 2, 11, 12, 13, 21, 22, 23, 31, 32, 41, 45, 100, 200, 201, 202, 203, 300, 301, 302, 500}
    used |= {600, 601, 602, 603, 700, 701, 702, 703}
    assert len(TEST_SEEDS) >= 8 and not set(TEST_SEEDS) & used and VALIDATION_SEED not in TEST_SEEDS


def test_the_interval_is_students_t_of_the_mean() -> None:
    lo, hi = t_interval([0.9, 0.92, 0.94, 0.96])
    assert lo == pytest.approx(0.93 - 3.182446 * 0.0258199 / 2, abs=1e-5) and hi == pytest.approx(
        0.93 + 0.041085, abs=1e-5
    )
    assert t_interval([0.5]) == (0.5, 0.5)


def test_worst_is_the_lowest_seed_and_for_lfr_the_highest() -> None:
    rows = [
        SeedResult(1, [], 1.0, {"precision": 0.96, "recall": 0.90, "iou": 0.70, "lfr": 0.10, "accuracy": 0.9}),
        SeedResult(2, [], 1.0, {"precision": 0.99, "recall": 0.80, "iou": 0.60, "lfr": 0.30, "accuracy": 0.8}),
    ]
    s = summarise(rows)
    assert s["recall"]["worst"] == 0.80 and s["recall"]["worst_seed"] == 2 and s["recall"]["mean"] == 0.85
    assert s["lfr"]["worst"] == 0.30 and s["precision"]["worst_seed"] == 1


def test_a_set_is_generated_once_and_reused_while_current(tmp_path: Path) -> None:
    first = first_person_set(tmp_path, 3999, 20, sequence_length=10)
    stamp = (first / "manifest.json").stat().st_mtime_ns
    assert first_person_set(tmp_path, 3999, 20, sequence_length=10) == first
    assert (first / "manifest.json").stat().st_mtime_ns == stamp
    m = json.loads((first / "manifest.json").read_text())
    m["renderer_sha256"] = "stale"
    (first / "manifest.json").write_text(json.dumps(m))
    again = first_person_set(tmp_path, 3999, 20, sequence_length=10)
    assert json.loads((again / "manifest.json").read_text())["renderer_sha256"] != "stale"
    assert len(list((again / "images").glob("*.jpg"))) == 20


def test_bench_accuracy_scores_seeds_at_a_threshold_from_the_validation_seed(tmp_path: Path) -> None:
    out = run_convoy(
        "bench",
        "accuracy",
        "--seeds",
        "3000,3001",
        "--threshold-seed",
        "3002",
        "--count",
        "150",
        "--cache",
        str(tmp_path),
        "--min-precision",
        "0.9",
        "--format",
        "json",
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r["seeds"] == [3000, 3001] and r["threshold_chosen_on"] == "validation seed 3002, P ≥ 0.9"
    assert [s["seed"] for s in r["per_seed"]] == [3000, 3001] and all(
        s["frames"] + s["ignored"] == 150 for s in r["per_seed"]
    )
    rec = r["summary"]["recall"]
    assert rec["ci95"][0] <= rec["mean"] <= rec["ci95"][1] and rec["worst"] <= rec["mean"]
    assert any(k.startswith("water=") for k in r["breakdown"]) and any(k.startswith("area") for k in r["breakdown"])
    bad = run_convoy("bench", "accuracy", "--seeds", "3000", "--threshold-seed", "3000", "--cache", str(tmp_path))
    assert bad.returncode == 2 and "is one of the test --seeds" in bad.stderr
    bad = run_convoy("bench", "accuracy", "--min-precision", "1.5", "--cache", str(tmp_path))
    assert bad.returncode == 2 and "expected a precision in (0, 1], got '1.5'" in bad.stderr


class _Always(Detector):
    """Fires at one confidence on every frame, on the image's centre."""

    def detect(self, image, t):
        return [Detection(Box(0.5, 0.5, 0.2, 0.2), 0.7)]


def test_robot_free_sets_raise_the_protocol_threshold_until_they_stay_quiet(tmp_path: Path) -> None:
    free = tmp_path / "free"
    generate("third-person", 6, 5, free, replace(TRAIN, negatives=1.0), scene_size=6)
    kw = {"seeds": [3000], "threshold_seed": 200, "count": 20}
    loose = score_protocol(_Always(), tmp_path, **kw)
    tight = score_protocol(_Always(), tmp_path, robot_free=read_robot_free([free]), max_fire_rate=0.0, **kw)
    assert loose["threshold"] == pytest.approx(0.7) and loose["summary"]["recall"]["mean"] == 1.0
    assert tight["threshold"] >= 0.7 and tight["summary"]["recall"]["mean"] == 0.0  # just above 0.7
    assert tight["threshold_chosen_on"] == "validation seed 200, ≤ 0 of 6 robot-free frames firing"
    assert tight["dont_care"] == "ignore"
