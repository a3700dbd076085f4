"""Run a detector over a labelled dataset and score it with the paper's metrics.

Frames are fed in order, sequence by sequence, through ``Detector.detect(image, t)`` one at a time
(``reset()`` between sequences, ``t = frame / fps``), exactly as the agent would call it, so a
temporal detector (RROLO) sees its history and the FPS is the per-frame rate of the whole call
(resize, network, decoding), without the JPEG decoding of the dataset.

With a ``tracker`` (a factory of :class:`~convoy.perception.tracker.BoxTracker`, a new one per sequence)
every frame's detections go through it in time order, and the frame's outcome is the tracker's box
with the track's confidence (which fades as the track goes stale) instead of the best detection:
the paper's metrics then score the detector and the tracker together, as it scores RROLO.

A frame whose only robot is don't care (partly in the image) and whose box overlaps it counts in no
figure (:func:`~convoy.eval.metrics.outcome`): it is left out of ``frames``, and ``counted`` says
which samples the frames are.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from convoy.data.reader import read_dataset
from convoy.data.sample import DatasetError, Sample, load_image
from convoy.eval.metrics import (
    MIN_PRECISION,
    FrameOutcome,
    Scores,
    best_detection,
    evaluate,
    false_alarm_threshold,
    outcome,
    scores_at,
)
from convoy.perception.detector import Detector
from convoy.perception.settings import TrackerSettings
from convoy.perception.tracker import BoxTracker, create_tracker, focal_from_fov
from convoy.types import Detection


@dataclass(frozen=True)
class DetectionRun:
    """A detector's outcomes on a dataset and its speed: ``frames[i]`` is sample ``counted[i]``'s."""

    frames: list[FrameOutcome]
    fps: float
    counted: list[int]
    ignored: int = 0
    """Frames left out: a detection on a don't-care robot."""

    def samples(self, samples: Sequence[Sample]) -> list[Sample]:
        """The counted ones of the ``samples`` this run was made on, aligned with ``frames``."""
        return [samples[i] for i in self.counted]


DONT_CARE_RULES = ("ignore", "robot-free")
"""What a don't-care robot is to the metrics: ``ignore`` (a detection on it counts in no figure, the
default) or ``robot-free`` (the rule before don't-care labels: the frame is robot-free)."""


def apply_dont_care(samples: Sequence[Sample], rule: str) -> list[Sample]:
    """The samples as ``rule`` (one of :data:`DONT_CARE_RULES`) scores them."""
    if rule not in DONT_CARE_RULES:
        raise ValueError(f"the don't-care rule must be one of {', '.join(DONT_CARE_RULES)}, got {rule!r}")
    return list(samples) if rule == "ignore" else [replace(s, dont_care=()) for s in samples]


def read_robot_free(paths: Sequence[Path]) -> list[Sample]:
    """Every frame of the robot-free validation sets at ``paths`` (``--robot-free``); a ``DatasetError``
    naming the set when one is missing, malformed or holds a robot."""
    out: list[Sample] = []
    for path in paths:
        samples = read_dataset(path)
        if with_robot := sum(1 for s in samples if s.truth is not None):
            raise DatasetError(
                f"{path}: {with_robot} of {len(samples)} frames have a robot; --robot-free takes robot-free sets"
            )
        out += samples
    return out


def robot_free_floor(
    detector: Detector, robot_free: Sequence[Sample], max_rate: float, fps: float = 15.0
) -> tuple[float, int, DetectionRun]:
    """The lowest threshold at which at most ``max_rate`` of the ``robot_free`` frames fire
    (:func:`~convoy.eval.metrics.false_alarm_threshold`), how many may, and the detector's run on them."""
    run = run_detector(detector, robot_free, fps=fps)
    floor, allowed = false_alarm_threshold(run.frames, max_rate)
    return floor, allowed, run


def in_time_order(samples: Sequence[Sample]) -> list[Sample]:
    """The samples sequence by sequence, each in frame order (single images keep their index order)."""
    return sorted(samples, key=lambda s: (s.sequence, s.frame))


def tracker_factory(name: str) -> Callable[[], BoxTracker] | None:
    """A factory of the registry's box tracker ``name`` for :func:`run_detector` (``"none"``: None).

    First-person frames carry no own turn rates, so the focal length (the simulated Aqua's) is unused.
    """
    if name == "none":
        return None
    return functools.partial(create_tracker, TrackerSettings(name=name), focal=focal_from_fov(74.0, 4 / 3))


def run_detector(
    detector: Detector,
    samples: Sequence[Sample],
    fps: float = 15.0,
    clock: Callable[[], float] = time.perf_counter,
    progress: Callable[[int, int], None] | None = None,
    tracker: Callable[[], BoxTracker] | None = None,
) -> DetectionRun:
    """Detect on every sample (in sequence order) and keep each frame's best detection (or track)."""
    frames: list[FrameOutcome] = []
    counted: list[int] = []
    busy = 0.0
    current = None
    track_by: BoxTracker | None = None
    for i, s in enumerate(samples):
        if s.sequence != current or not s.sequence:
            detector.reset()
            track_by = tracker() if tracker is not None else None
            current = s.sequence
            last_t = None
        image = load_image(s.image)
        t = s.frame / fps
        t0 = clock()
        dets = detector.detect(image, t)
        if track_by is None:
            out = best_detection(dets)
        else:
            if last_t is not None and t < last_t:
                raise ValueError(f"{s.image}: frame {s.frame} of sequence {s.sequence!r} comes after a later frame")
            last_t = t
            track = track_by.update(dets, t)
            out = None if track is None else Detection(track.box.clipped(), track.confidence)
        busy += clock() - t0
        if (o := outcome(s.truth, s.dont_care, out)) is not None:
            frames.append(o)
            counted.append(i)
        if progress is not None:
            progress(i + 1, len(samples))
    fps = len(samples) / busy if busy > 0 else 0.0
    return DetectionRun(frames, fps, counted, len(samples) - len(counted))


def score_run(
    run: DetectionRun, threshold: float | None = None, min_precision: float = MIN_PRECISION
) -> tuple[Scores, dict[str, float | int | bool]]:
    """The paper's figures of a run (at the PR-curve threshold for ``min_precision`` unless a threshold
    is given), with ``fps`` and ``ignored`` (frames left out: a detection on a don't-care robot) added."""
    scores = evaluate(run.frames, threshold, min_precision)
    return scores, {**scores.as_dict(), "fps": run.fps, "ignored": run.ignored}


AREA_BUCKETS = ((0.01, "area<1%"), (0.05, "area 1-5%"), (0.2, "area 5-20%"), (float("inf"), "area>20%"))


def breakdown(
    samples: Sequence[Sample],
    frames: Sequence[FrameOutcome],
    threshold: float,
    conditions: dict[str, dict] | None = None,
) -> dict[str, dict[str, float | int]]:
    """The figures at ``threshold`` per group: per condition of the sequence (water, background,
    appearance from a generated dataset's manifest ``sequence_conditions``) and per true box area.

    Box-area groups hold only frames with the robot, so they show recall and IoU, not precision.
    """
    groups: dict[str, list[FrameOutcome]] = {}
    for s, fr in zip(samples, frames, strict=True):
        for key in ("water", "background", "appearance"):
            value = (conditions or {}).get(s.sequence, {}).get(key)
            if value is not None:
                groups.setdefault(f"{key}={value}", []).append(fr)
        if s.truth is not None:
            label = next(name for limit, name in AREA_BUCKETS if s.truth.area < limit)
            groups.setdefault(label, []).append(fr)
    keys = ("frames", "precision", "recall", "iou", "lfr", "fp", "fn")
    scores = {name: scores_at(groups[name], threshold) for name in sorted(groups)}
    return {name: {k: getattr(sc, k) for k in keys} for name, sc in scores.items()}
