"""Run a detector over a labelled dataset and score it with the paper's metrics.

Frames are fed in order, sequence by sequence, through ``Detector.detect(image, t)`` one at a time
(``reset()`` between sequences, ``t = frame / fps``), exactly as the agent would call it, so a
temporal detector (RROLO) sees its history and the FPS is the per-frame rate of the whole call
(resize, network, decoding), without the JPEG decoding of the dataset.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from convoy.data.sample import Sample, load_image
from convoy.eval.metrics import FrameOutcome, Scores, best_detection, evaluate, scores_at
from convoy.perception.detector import Detector


@dataclass(frozen=True)
class DetectionRun:
    """A detector's outcomes on a dataset and its speed."""

    frames: list[FrameOutcome]
    fps: float
    seconds: float


def run_detector(
    detector: Detector,
    samples: Sequence[Sample],
    fps: float = 15.0,
    clock: Callable[[], float] = time.perf_counter,
    progress: Callable[[int, int], None] | None = None,
) -> DetectionRun:
    """Detect on every sample (in sequence order) and keep each frame's best detection."""
    frames: list[FrameOutcome] = []
    busy = 0.0
    current = None
    for i, s in enumerate(samples):
        if s.sequence != current or not s.sequence:
            detector.reset()
            current = s.sequence
        image = load_image(s.image)
        t0 = clock()
        dets = detector.detect(image, s.frame / fps)
        busy += clock() - t0
        frames.append((s.truth, best_detection(dets)))
        if progress is not None:
            progress(i + 1, len(samples))
    return DetectionRun(frames, len(samples) / busy if busy > 0 else 0.0, busy)


def score_run(run: DetectionRun, threshold: float | None = None) -> tuple[Scores, dict[str, float | int | bool]]:
    """The paper's figures of a run (at the PR-curve threshold unless one is given), with ``fps`` added."""
    scores = evaluate(run.frames, threshold)
    row = scores.as_dict()
    row["fps"] = run.fps
    return scores, row


AREA_BUCKETS = ((0.01, "area<1%"), (0.05, "area 1-5%"), (0.2, "area 5-20%"), (float("inf"), "area>20%"))


def breakdown(
    samples: Sequence[Sample], frames: Sequence[FrameOutcome], threshold: float, conditions: dict[str, dict] | None = None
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
    out = {}
    for name in sorted(groups):
        sc = scores_at(groups[name], threshold)
        out[name] = {"frames": sc.frames, "precision": sc.precision, "recall": sc.recall, "iou": sc.iou, "lfr": sc.lfr,
                     "fp": sc.fp, "fn": sc.fn}
    return out
