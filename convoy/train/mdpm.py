"""Fitting MDPM's pre-filter and its amplitude threshold to the robot on training frames (Table I's MDPM row).

The original MDPM finds a diver's flippers through a hand-set HSV range of their colour. Ours
learns both of its hand-set parts from labelled training data instead:

1. **Colour model.** Each training frame is blurred as the detector does it and turned to HSV
   (:func:`~convoy.perception.mdpm.learnt_hsv`); a histogram of the pixels inside the labelled robot boxes and one of the pixels outside
   them (``bins`` h × s × v). A box holds water as well as robot, so the inside histogram is
   unmixed first: the share of water in it is read off the commonest water colours and taken away.
   Then P(robot | colour) = p_robot / (p_robot + p_water), equal priors (``alpha`` pseudo-counts of
   water in every bin, so a colour too rare to tell maps near 0, not ½).
   This becomes the per-pixel map (``mask = "learnt"``).
2. **Amplitude threshold.** ``min_amplitude`` is chosen on the training *sequences*: each candidate
   on a geometric grid runs the whole detector over them, every box it gives counted (MDPM's own
   rule: a box when the band amplitude reaches the threshold), and the one with the best accuracy ×
   IoU (the paper's ACC and IoU) is kept; ties go to the higher threshold. (Recall × IoU at the
   P ≥ 0.95 confidence rule, what the networks are kept by, is degenerate here: MDPM's strongest
   responses are not always on the robot, so that rule often keeps a handful of frames.) The
   confidence threshold of the comparison is chosen afterwards on validation data, as for every row.

Nothing here looks at a test or validation water. ``convoy train --model mdpm`` calls :func:`fit_mdpm`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from convoy.data.sample import DatasetError, Sample, load_image
from convoy.eval.detection import run_detector
from convoy.eval.metrics import evaluate
from convoy.perception.mdpm import HSV_RANGES, ColourModel, MDPMDetector, MDPMSettings, learnt_hsv, save_mdpm
from convoy.types import Box

BINS = (30, 16, 16)
AMPLITUDES = tuple(float(a) for a in np.geomspace(0.005, 0.16, 11))
"""The candidate ``min_amplitude`` values (in the map's units: 0.1 = a 10 % swing of P(robot))."""


def fit_colour(samples: Sequence[Sample], *, bins: tuple[int, int, int] = BINS, alpha: float = 10.0) -> ColourModel:
    """P(robot | HSV colour) from the pixels inside and outside the robot boxes of ``samples``."""
    import cv2

    if not any(s.boxes for s in samples):
        raise DatasetError("mdpm: the colour model needs training frames with a robot in view; these have none")
    inside = np.zeros(bins, np.float64)
    outside = np.zeros(bins, np.float64)
    for s in samples:
        hsv = learnt_hsv(load_image(s.image))
        robot = _fill(np.zeros(hsv.shape[:2], np.uint8), s.boxes)
        seen = _fill(robot.copy(), s.dont_care)  # a robot partly in view is neither robot nor water here
        if s.boxes:
            inside += cv2.calcHist([hsv], [0, 1, 2], robot, list(bins), HSV_RANGES)
        outside += cv2.calcHist([hsv], [0, 1, 2], cv2.bitwise_not(seen), list(bins), HSV_RANGES)
    # The boxes hold water too: inside = π·robot + (1 − π)·water, with water's colours those outside.
    # (1 − π) is the inside/outside ratio on the commonest water colours (those holding 80 % of the
    # outside pixels, weighted median); what is left is the robot's. Then P(robot | colour) with
    # equal priors, ``alpha`` pseudo-counts of water in every bin so a colour too rare to tell maps near 0.
    p_in, p_out = inside / max(inside.sum(), 1.0), outside / max(outside.sum(), 1.0)
    order = np.argsort(-p_out, axis=None)
    water = order[: int(np.searchsorted(np.cumsum(p_out.flat[order]), 0.8)) + 1]  # the commonest 80 % of water
    ratio, weight = p_in.flat[water] / p_out.flat[water], p_out.flat[water]
    by = np.argsort(ratio)
    half = min(np.searchsorted(np.cumsum(weight[by]), 0.5 * weight.sum()), len(by) - 1)
    mix = float(np.clip(ratio[by][half], 0.0, 0.95))
    robot = np.maximum(p_in - mix * p_out, 0.0) / (1.0 - mix)
    n = outside.sum()
    posterior = robot * n / (robot * n + outside + alpha)
    return ColourModel(posterior.astype(np.float32))


def _fill(mask: np.ndarray, boxes: Sequence[Box]) -> np.ndarray:
    """``mask`` with the pixels of ``boxes`` (normalised) set to 255."""
    h, w = mask.shape
    for b in boxes:
        x0, y0, x1, y1 = (int(round(v * s)) for v, s in zip(b.xyxy(), (w, h, w, h), strict=True))
        mask[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)] = 255
    return mask


def _sequences(samples: Sequence[Sample]) -> list[Sample]:
    seqs = sorted({s.sequence for s in samples})
    if not seqs or seqs == [""]:
        raise DatasetError(
            "mdpm: the amplitude threshold is fitted on sequences; these frames have none (use first-person data)"
        )
    return [s for s in samples if s.sequence]


def fit_mdpm(
    samples: Sequence[Sample],
    out: Path,
    *,
    base: MDPMSettings = MDPMSettings(),
    colour_frames: int = 1500,
    amplitude_sequences: int = 12,
    amplitudes: Sequence[float] = AMPLITUDES,
    seed: int = 0,
    fps: float = 15.0,
    data_desc: str = "",
    log: Callable[[str], None] = lambda m: print(m, file=sys.stderr, flush=True),
    clock: Callable[[], float] = time.monotonic,
) -> dict[str, Any]:
    """Learn the colour model (on up to ``colour_frames`` frames) and ``min_amplitude`` (on up to
    ``amplitude_sequences`` whole sequences) from ``samples``; write the weights to ``out``."""
    t0 = clock()
    rng = np.random.default_rng([seed, 13])
    seq_samples = _sequences(samples)
    names = sorted({s.sequence for s in seq_samples})
    chosen = {names[i] for i in rng.permutation(len(names))[:amplitude_sequences]}
    pick = rng.permutation(len(samples))[:colour_frames]
    colour = fit_colour([samples[i] for i in sorted(pick)])
    log(f"mdpm: colour model {colour.bins} from {len(pick)} frames in {clock() - t0:.0f} s")

    seq = [s for s in seq_samples if s.sequence in chosen]
    history = []
    best: tuple[float, float] | None = None
    for a in amplitudes:
        settings = replace(base, mask="learnt", min_amplitude=a)
        run = run_detector(MDPMDetector(settings, colour), seq, fps=fps)
        scores = evaluate(run.frames, threshold=0.0).as_dict()
        score = scores["accuracy"] * scores["iou"]
        history.append(
            {
                "min_amplitude": round(a, 5),
                "score": round(score, 5),
                **{k: round(scores[k], 4) for k in ("accuracy", "precision", "recall", "iou", "lfr")},
            }
        )
        log(" ".join(f"{k}={v}" for k, v in history[-1].items()))
        if best is None or score >= best[0]:
            best = (score, a)
    assert best is not None
    chosen_settings = {"mask": "learnt", "min_amplitude": round(best[1], 6)}
    meta = {
        "trained": {
            "data": data_desc,
            "colour_frames": int(len(pick)),
            "amplitude_sequences": sorted(chosen),
            "amplitude_frames": len(seq),
            "bins": list(colour.bins),
            "seed": seed,
            "base": asdict(base),
        },
        "history": history,
        "train_seconds": round(clock() - t0, 1),
    }
    save_mdpm(out, colour, chosen_settings, meta)
    log(f"mdpm: min_amplitude {best[1]:.4f} (accuracy × IoU {best[0]:.4f}) → {out}")
    return {
        "out": str(out),
        "settings": chosen_settings,
        "best_score": best[0],
        "history": history,
        "train_seconds": meta["train_seconds"],
    }
