"""The paper's metrics on hand-counted cases."""

from __future__ import annotations

import pytest

from convoy.eval.metrics import best_detection, choose_threshold, evaluate, outcome, pr_curve, save_pr_curve, scores_at
from convoy.types import Box, Detection

GT = Box(0.5, 0.5, 0.2, 0.2)
EXACT = Box(0.5, 0.5, 0.2, 0.2)
HALF = Box(0.55, 0.5, 0.2, 0.2)  # IoU = 0.1·0.2 / (0.08 − 0.02)·… = 0.6
POOR = Box(0.6, 0.5, 0.2, 0.2)  # IoU = 1/3


def D(box: Box, c: float) -> Detection:
    return Detection(box, c)


FRAMES = [
    (GT, D(EXACT, 0.9)),  # TP, IoU 1
    (GT, D(POOR, 0.8)),  # TP, IoU 1/3 (a localisation failure)
    (GT, D(HALF, 0.3)),  # TP at τ ≤ 0.3, else FN
    (GT, None),  # FN
    (None, D(EXACT, 0.6)),  # FP at τ ≤ 0.6, else TN
    (None, None),  # TN
]


@pytest.mark.parametrize(
    "threshold, tp, fp, tn, fn, accuracy, precision, recall, iou, lfr",
    [
        (0.85, 1, 0, 2, 3, 3 / 6, 1.0, 1 / 4, 1.0, 0.0),
        (0.7, 2, 0, 2, 2, 4 / 6, 1.0, 2 / 4, (1 + 1 / 3) / 2, 1 / 2),
        (0.5, 2, 1, 1, 2, 3 / 6, 2 / 3, 2 / 4, (1 + 1 / 3) / 2, 1 / 2),
        (0.1, 3, 1, 1, 1, 4 / 6, 3 / 4, 3 / 4, (1 + 1 / 3 + 0.6) / 3, 1 / 3),
        (0.95, 0, 0, 2, 4, 2 / 6, 0.0, 0.0, 0.0, 0.0),
    ],
)
def test_counts_and_figures(threshold, tp, fp, tn, fn, accuracy, precision, recall, iou, lfr):
    s = scores_at(FRAMES, threshold)
    assert (s.tp, s.fp, s.tn, s.fn, s.frames) == (tp, fp, tn, fn, 6)
    assert s.accuracy == pytest.approx(accuracy)
    assert s.precision == pytest.approx(precision)
    assert s.recall == pytest.approx(recall)
    assert s.iou == pytest.approx(iou)
    assert s.lfr == pytest.approx(lfr)


def test_threshold_is_best_recall_with_precision_at_least_095():
    # at 0.8 and 0.9 precision is 1; at 0.6 it drops to 2/3: the best precise recall is at 0.8
    assert choose_threshold(FRAMES) == (0.8, True)
    s = evaluate(FRAMES)
    assert s.threshold == 0.8 and s.precision_met and s.recall == pytest.approx(0.5)


def test_threshold_falls_back_to_most_precise_when_095_is_out_of_reach():
    frames = [(None, D(EXACT, 0.9)), (GT, D(EXACT, 0.5)), (None, D(EXACT, 0.4)), (GT, D(EXACT, 0.3))]
    thr, met = choose_threshold(frames)
    assert not met and thr == 0.3  # precision 1/2 at 0.5 and at 0.3 (beats 0 and 1/3); 0.3 has the better recall
    assert choose_threshold([(GT, None)]) == (1.0, False)


def test_pr_curve_has_one_point_per_distinct_confidence():
    c = pr_curve(FRAMES)
    assert c.thresholds.tolist() == [0.9, 0.8, 0.6, 0.3]
    assert c.precision.tolist() == pytest.approx([1.0, 1.0, 2 / 3, 3 / 4])
    assert c.recall.tolist() == pytest.approx([0.25, 0.5, 0.5, 0.75])


def test_best_detection_picks_the_most_confident():
    assert best_detection([D(POOR, 0.2), D(EXACT, 0.7)]).confidence == 0.7
    assert best_detection([]) is None


def test_pr_curve_png_is_written(tmp_path):
    path = save_pr_curve(FRAMES, tmp_path / "pr.png", "test", evaluate(FRAMES))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_frame_counts_in_no_figure_only_when_its_detection_overlaps_a_dont_care_robot():
    edge = Box(0.03, 0.5, 0.06, 0.3)
    touching = D(Box(0.08, 0.5, 0.1, 0.3), 0.9)  # shares 0.01 of width with the edge robot
    assert outcome(None, (edge,), touching) is None
    assert outcome(None, (edge,), D(EXACT, 0.9)) == (None, D(EXACT, 0.9))  # elsewhere: a robot-free frame
    assert outcome(None, (edge,), None) == (None, None)  # nothing fired: a TN
    assert outcome(GT, (edge,), touching) == (GT, touching)  # a robot in view is scored as ever
    assert outcome(None, (), touching) == (None, touching)
