"""The paper's detection metrics (§VI), as pure functions over per-frame outcomes.

One frame is ``(truth, prediction)``: the ground-truth box or ``None`` when the robot is not in the
image, and the detector's best detection (box and confidence) or ``None``. At a confidence threshold
τ a frame is *positive* when it has a prediction with confidence ≥ τ; then

- TP: positive, robot present (whatever the IoU; a poor box counts as a localisation failure)
- FP: positive, robot absent;  TN: negative, robot absent;  FN: negative, robot present

as in the authors' evaluation code (``notes/paper-code.md`` §6), and

- a frame whose only robot is *don't care* (partly in the image, under the labels' visible cut-off,
  :data:`convoy.data.yolo.DONT_CARE`) and whose detection overlaps it counts in no figure: by the same
  rule as a TP (whatever the IoU) the detector has seen that robot, and the labels do not ask it to
  (:func:`outcome`); without a detection, or with one elsewhere, it is a robot-free frame (TN or FP),

- accuracy ``(TP + TN) / N``, precision ``TP / (TP + FP)``, recall ``TP / (TP + FN)``,
- ``iou``: mean IoU of the predicted with the true box over the TPs,
- ``lfr``: localisation failure rate, the fraction of TPs with IoU < 0.5,
- the threshold: of the points of the precision–recall curve with precision ≥ 0.95, the one with
  the best recall (ties: the highest threshold); when no point reaches 0.95, the most precise one,
  with ``precision_met = False``.

An empty denominator gives 0.0 (a detector that never fires has precision 0 here, not NaN), so
every figure is a finite number that JSON can carry.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from convoy.eval.plots import pyplot, save_figure
from convoy.types import Box, Detection

FrameOutcome = tuple[Box | None, Detection | None]
"""One frame: (ground-truth box or None, best detection or None)."""

MIN_PRECISION = 0.95
IOU_FAILURE = 0.5


@dataclass(frozen=True)
class Scores:
    """The paper's figures at one threshold, with the counts they come from."""

    accuracy: float
    precision: float
    recall: float
    iou: float
    lfr: float
    threshold: float
    tp: int
    fp: int
    tn: int
    fn: int
    frames: int
    precision_met: bool = True

    def as_dict(self) -> dict[str, float | int | bool]:
        return asdict(self)


@dataclass(frozen=True)
class PRCurve:
    """Precision and recall at each distinct confidence (descending thresholds)."""

    thresholds: np.ndarray
    precision: np.ndarray
    recall: np.ndarray


def outcome(truth: Box | None, dont_care: Iterable[Box], pred: Detection | None) -> FrameOutcome | None:
    """One frame's outcome, or None when the frame counts in no figure: no robot to find, and the
    prediction overlaps a don't-care robot (see above)."""
    if truth is None and pred is not None and any(pred.box.intersection(d) > 0 for d in dont_care):
        return None
    return truth, pred


def _arrays(frames: Sequence[FrameOutcome]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(present, confidence or -inf, IoU of prediction with truth or 0) per frame."""
    n = len(frames)
    present = np.zeros(n, bool)
    conf = np.full(n, -np.inf)
    iou = np.zeros(n)
    for i, (truth, pred) in enumerate(frames):
        present[i] = truth is not None
        if pred is not None:
            conf[i] = pred.confidence
            if truth is not None:
                iou[i] = truth.iou(pred.box)
    return present, conf, iou


def _div(a: float, b: float) -> float:
    return float(a) / float(b) if b else 0.0


def scores_at(frames: Sequence[FrameOutcome], threshold: float, precision_met: bool = True) -> Scores:
    """The figures with frames positive at confidence ≥ ``threshold``."""
    present, conf, iou = _arrays(frames)
    positive = conf >= threshold
    tp_mask = positive & present
    tp = int(tp_mask.sum())
    fp = int((positive & ~present).sum())
    tn = int((~positive & ~present).sum())
    fn = int((~positive & present).sum())
    tp_iou = iou[tp_mask]
    return Scores(
        accuracy=_div(tp + tn, len(frames)),
        precision=_div(tp, tp + fp),
        recall=_div(tp, tp + fn),
        iou=float(tp_iou.mean()) if tp else 0.0,
        lfr=_div(int((tp_iou < IOU_FAILURE).sum()), tp),
        threshold=float(threshold),
        tp=tp,
        fp=fp,
        tn=tn,
        fn=fn,
        frames=len(frames),
        precision_met=precision_met,
    )


def pr_curve(frames: Sequence[FrameOutcome]) -> PRCurve:
    """Precision and recall with the threshold at each distinct prediction confidence, highest first."""
    present, conf, _ = _arrays(frames)
    has = np.isfinite(conf)
    c, p = conf[has], present[has]
    order = np.argsort(-c, kind="stable")
    c, p = c[order], p[order]
    tp = np.cumsum(p)
    fp = np.cumsum(~p)
    last = np.r_[np.flatnonzero(np.diff(c) != 0), c.size - 1] if c.size else np.zeros(0, int)
    positives = int(present.sum())
    precision = tp[last] / np.maximum(tp[last] + fp[last], 1)
    recall = tp[last] / positives if positives else np.zeros(last.size)
    return PRCurve(thresholds=c[last], precision=precision.astype(float), recall=recall.astype(float))


def choose_threshold(frames: Sequence[FrameOutcome], min_precision: float = MIN_PRECISION) -> tuple[float, bool]:
    """The paper's threshold: best recall among curve points with precision ≥ ``min_precision``.

    Returns ``(threshold, met)``; ``met`` is False when no point is precise enough, and the threshold
    is then that of the most precise point. With no predictions at all: ``(1.0, False)``.
    """
    curve = pr_curve(frames)
    if curve.thresholds.size == 0:
        return 1.0, False
    ok = curve.precision >= min_precision
    if ok.any():
        idx = np.flatnonzero(ok)
        best = idx[curve.recall[idx] == curve.recall[idx].max()]
        return float(curve.thresholds[best].max()), True
    best = np.flatnonzero(curve.precision == curve.precision.max())
    best = best[curve.recall[best] == curve.recall[best].max()]
    return float(curve.thresholds[best].max()), False


def false_alarm_threshold(frames: Sequence[FrameOutcome], max_rate: float) -> tuple[float, int]:
    """The lowest threshold at which at most ``max_rate`` of the robot-free ``frames`` fire, and that
    many (``floor(max_rate · N)``); 0.0 when fewer fire at any threshold."""
    if any(truth is not None for truth, _ in frames):
        raise ValueError("false_alarm_threshold takes robot-free frames only")
    allowed = math.floor(max_rate * len(frames) + 1e-9)
    conf = sorted((pred.confidence for _, pred in frames if pred is not None), reverse=True)
    if len(conf) <= allowed:
        return 0.0, allowed
    return float(np.nextafter(conf[allowed], np.inf)), allowed


def evaluate(
    frames: Sequence[FrameOutcome], threshold: float | None = None, min_precision: float = MIN_PRECISION
) -> Scores:
    """The figures at ``threshold``, or at the paper's threshold chosen from the PR curve when ``None``."""
    if threshold is None:
        threshold, met = choose_threshold(frames, min_precision)
        return scores_at(frames, threshold, met)
    return scores_at(frames, threshold)


def best_detection(detections: Iterable[Detection]) -> Detection | None:
    """The most confident detection of a frame (the paper scores one box per frame), or None."""
    return max(detections, key=lambda d: d.confidence, default=None)


def save_pr_curve(frames: Sequence[FrameOutcome], path: Path, title: str = "", chosen: Scores | None = None) -> Path:
    """Plot the precision–recall curve (and the chosen operating point) as a PNG at ``path`` (matplotlib, Agg)."""
    plt = pyplot()
    curve = pr_curve(frames)
    fig, ax = plt.subplots(figsize=(4.5, 4.0), dpi=120)
    ax.plot(curve.recall, curve.precision, lw=1.5)
    ax.axhline(MIN_PRECISION, color="grey", lw=0.8, ls="--", label=f"precision {MIN_PRECISION}")
    if chosen is not None:
        ax.plot([chosen.recall], [chosen.precision], "o", color="C3", label=f"τ = {chosen.threshold:.3f}")
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1.01), ylim=(0, 1.01))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    return save_figure(plt, fig, Path(path))
