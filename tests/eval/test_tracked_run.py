"""The detector-plus-tracker run of ``convoy eval --tracker``: time order, a tracker per sequence."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from convoy.data.sample import Sample
from convoy.eval.detection import apply_dont_care, in_time_order, run_detector, score_run
from convoy.perception.detector import Detector
from convoy.perception.settings import TrackerSettings
from convoy.perception.tracker import create_tracker, focal_from_fov
from convoy.types import Box, Detection

TRUTH = Box(0.5, 0.5, 0.2, 0.2)


class Scripted(Detector):
    """Returns the truth on every frame but the ones listed as missed."""

    def __init__(self, missed: set[float]) -> None:
        self.missed = missed
        self.times: list[float] = []

    def detect(self, image: np.ndarray, t: float) -> list[Detection]:
        self.times.append(t)
        return [] if t in self.missed else [Detection(TRUTH, 0.9)]


@pytest.fixture()
def image(tmp_path: Path) -> Path:
    import cv2

    path = tmp_path / "frame.png"
    cv2.imwrite(str(path), np.zeros((24, 32, 3), np.uint8))
    return path


def _samples(image: Path, sequences: dict[str, int]) -> list[Sample]:
    return [Sample(image, (TRUTH,), seq, f) for seq, n in sequences.items() for f in range(n, 0, -1)]


def test_in_time_order_sorts_frames_within_each_sequence(image: Path) -> None:
    ordered = in_time_order(_samples(image, {"b": 3, "a": 2}))
    assert [(s.sequence, s.frame) for s in ordered] == [("a", 1), ("a", 2), ("b", 1), ("b", 2), ("b", 3)]


@pytest.mark.parametrize(("name", "filled"), [("kalman", True), ("hold", True), ("none", False)])
def test_a_missed_frame_is_filled_by_the_tracker_and_each_sequence_starts_afresh(
    image: Path, name: str, filled: bool
) -> None:
    samples = in_time_order(_samples(image, {"a": 5, "b": 5}))
    det = Scripted(missed={3 / 15})
    factory = (
        None
        if name == "none"
        else functools.partial(create_tracker, TrackerSettings(name=name), focal=focal_from_fov(74.0, 4 / 3))
    )
    run = run_detector(det, samples, fps=15.0, tracker=factory)
    outcomes = [pred for _, pred in run.frames]
    missed = [i for i, s in enumerate(samples) if s.frame == 3]
    assert all((outcomes[i] is not None) == filled for i in missed)
    if filled:
        assert all(outcomes[i].box.iou(TRUTH) > 0.95 and outcomes[i].confidence < 0.9 for i in missed)
    # Time restarts with each sequence: a tracker per sequence, so no "time went backwards".
    assert det.times == [f / 15 for f in (1, 2, 3, 4, 5)] * 2


def test_frames_out_of_order_within_a_sequence_are_a_value_error(image: Path) -> None:
    samples = _samples(image, {"a": 3})  # frames 3, 2, 1
    factory = functools.partial(create_tracker, TrackerSettings(), focal=focal_from_fov(74.0, 4 / 3))
    with pytest.raises(ValueError, match="comes after a later frame"):
        run_detector(Scripted(set()), samples, tracker=factory)


def test_a_detection_on_a_dont_care_robot_counts_in_no_figure_and_one_elsewhere_is_a_false_positive(image):
    edge = Box(0.02, 0.5, 0.04, 0.2)  # a robot leaving the image at its left edge
    samples = [
        Sample(image, (), "s", 1, (edge,)),  # the detector fires on the truth box, away from the edge: FP
        Sample(image, (), "s", 2, (TRUTH,)),  # it fires on the don't-care robot: not counted
        Sample(image, (TRUTH,), "s", 3),  # a robot in view: TP
        Sample(image, (), "s", 4),  # robot-free: FP
    ]
    run = run_detector(Scripted(set()), samples)
    assert run.counted == [0, 2, 3] and run.ignored == 1
    assert [s.frame for s in run.samples(samples)] == [1, 3, 4]
    scores, row = score_run(run, threshold=0.5)
    assert (scores.tp, scores.fp, scores.tn, scores.fn) == (1, 2, 0, 0) and row["ignored"] == 1
    old = run_detector(Scripted(set()), apply_dont_care(samples, "robot-free"))
    assert old.ignored == 0 and score_run(old, threshold=0.5)[0].fp == 3
    with pytest.raises(ValueError, match="don't-care rule must be one of ignore, robot-free"):
        apply_dont_care(samples, "skip")
