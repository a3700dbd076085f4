"""The accuracy protocol: a detector scored over many first-person sets that chose nothing.

One seed's figures say little: ten sequences are a small sample of water, light and motion, and a
seed scored while candidates were picked is validation, not test. The protocol therefore

1. picks the confidence threshold once, on a *validation* set (``threshold_seed``, by default 200,
   the seed the shipped weights' threshold was chosen on), at the paper's rule (best recall with
   precision ≥ 0.95, or a stricter ``min_precision``), and fixes it;
2. scores K *test* sets rendered with the test tables (water types, depths and an appearance that
   training never sees) from K seeds that no training run, candidate choice or tuning used
   (:data:`TEST_SEEDS`), each at that fixed threshold;
3. reports every metric's mean, its lowest (or, for LFR, highest) seed and a 95% interval of the
   mean (Student's t over the K seeds), and the breakdown by water, background, appearance and box
   area over all K sets pooled.

Datasets are generated on first use under a cache folder and reused while the renderer, the
generator and the arguments are the same (their manifest says so).
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from scipy.stats import t as student_t

from convoy.data.generate import GENERATOR_VERSION, generate, renderer_digest
from convoy.data.reader import read_dataset
from convoy.data.sample import Sample
from convoy.eval.detection import apply_dont_care, breakdown, in_time_order, robot_free_floor, run_detector
from convoy.eval.metrics import MIN_PRECISION, FrameOutcome, choose_threshold, scores_at
from convoy.perception.detector import Detector

TEST_SEEDS = tuple(range(3000, 3008))
"""Seeds no training, candidate choice or tuning has used (those were 0–2, 11–13, 21–23, 31, 32, 41, 45, 100, 200,
201–203, 300–302, 500, 600–603, 700–703). 3100–3107 and 3200–3207 are two more such sets (``--seeds 3100-3107``).
3000–3007 and 3100–3107 have since been scored for a ship decision (WideYOLO w2, 2026-12-21), and 3200–3207
for the next (WideYOLO w4, 2026-12-21), so a later decision needs seeds none of these used (3300 on)."""

VALIDATION_SEED = 200
"""The seed the confidence threshold is chosen on (the shipped weights' own validation seed)."""

METRICS = ("precision", "recall", "iou", "lfr", "accuracy")
WORSE_IS_HIGHER = {"lfr"}


def first_person_set(root: Path, seed: int, count: int, sequence_length: int = 150) -> Path:
    """The first-person test-table set of ``seed`` under ``root`` (generated unless a current one is there)."""
    out = root / f"first-person-s{seed}-n{count}"
    manifest = out / "manifest.json"
    if manifest.is_file():
        try:
            m = json.loads(manifest.read_text())
        except (OSError, ValueError):
            m = {}
        if (
            m.get("renderer_sha256") == renderer_digest()
            and m.get("version") == GENERATOR_VERSION
            and (m.get("seed"), m.get("count"), m.get("sequence_length")) == (seed, count, sequence_length)
        ):
            return out
    if out.exists():
        shutil.rmtree(out)
    command = f"convoy dataset generate --kind first-person --count {count} --seed {seed} --out {out}"
    generate("first-person", count, seed, out, sequence_length=sequence_length, command=command)
    return out


def t_interval(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float]:
    """The ``confidence`` interval of the mean of ``values`` (Student's t; a point when only one)."""
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, mean
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = float(student_t.ppf(0.5 + confidence / 2, n - 1)) * sd / math.sqrt(n)
    return mean - half, mean + half


@dataclass(frozen=True)
class SeedResult:
    seed: int
    frames: list[FrameOutcome]
    fps: float
    figures: dict


def summarise(per_seed: Sequence[SeedResult]) -> dict:
    """Mean, worst seed and 95% interval of every metric over the seeds."""
    out = {}
    for m in METRICS:
        vals = [r.figures[m] for r in per_seed]
        worst = max if m in WORSE_IS_HIGHER else min
        w = worst(per_seed, key=lambda r, m=m: r.figures[m])
        lo, hi = t_interval(vals)
        out[m] = {
            "mean": round(sum(vals) / len(vals), 4),
            "worst": round(w.figures[m], 4),
            "worst_seed": w.seed,
            "ci95": [round(lo, 4), round(hi, 4)],
        }
    return out


def score_protocol(
    detector: Detector,
    root: Path,
    *,
    seeds: Sequence[int] = TEST_SEEDS,
    threshold_seed: int = VALIDATION_SEED,
    count: int = 1500,
    fps: float = 15.0,
    tracker: Callable | None = None,
    threshold: float | None = None,
    min_precision: float = MIN_PRECISION,
    dont_care: str = "ignore",
    robot_free: Sequence[Sample] = (),
    max_fire_rate: float | None = None,
    log: Callable[[str], None] = lambda m: None,
    frames_out: list[FrameOutcome] | None = None,
) -> dict:
    """Score ``detector`` (through ``tracker`` when given) by the protocol; the result as a dict.

    ``frames_out``, when given, receives every test frame's outcome (the seeds pooled, in order),
    for curves and scatter plots over the whole protocol. ``min_precision`` is the precision the
    threshold must reach on the validation set (the paper's 0.95 by default). ``dont_care`` is the
    rule for robots only partly in view (:data:`~convoy.eval.detection.DONT_CARE_RULES`). With
    ``robot_free`` frames (validation sets, pooled: :func:`~convoy.eval.detection.read_robot_free`) and
    ``max_fire_rate``, the chosen threshold is raised until at most that share of them fire
    (:func:`~convoy.eval.detection.robot_free_floor`)."""
    if threshold_seed in seeds:
        raise ValueError(f"the threshold seed {threshold_seed} must not be one of the test seeds {list(seeds)}")
    if threshold is None:
        val = first_person_set(root, threshold_seed, count)
        val_samples = apply_dont_care(in_time_order(read_dataset(val)), dont_care)
        run = run_detector(detector, val_samples, fps=fps, tracker=tracker)
        threshold, met = choose_threshold(run.frames, min_precision)
        log(
            f"threshold {threshold:.4f} chosen on validation seed {threshold_seed} "
            f"(P ≥ {min_precision:g} {'met' if met else 'NOT met'})"
        )
        chosen_on = f"validation seed {threshold_seed}" + (
            "" if min_precision == MIN_PRECISION else f", P ≥ {min_precision:g}"
        )
        if robot_free and max_fire_rate is not None:
            floor, allowed, _ = robot_free_floor(detector, robot_free, max_fire_rate, fps)
            threshold = max(threshold, floor)
            chosen_on += f", ≤ {allowed} of {len(robot_free)} robot-free frames firing"
            log(f"threshold {threshold:.4f} with at most {allowed} of {len(robot_free)} robot-free frames firing")
    else:
        chosen_on = "given"
    per_seed: list[SeedResult] = []
    pooled_samples, pooled_frames, conditions = [], [], {}
    for seed in seeds:
        path = first_person_set(root, seed, count)
        samples = apply_dont_care(in_time_order(read_dataset(path)), dont_care)
        run = run_detector(detector, samples, fps=fps, tracker=tracker)
        sc = scores_at(run.frames, threshold)
        figures = {m: getattr(sc, m) for m in METRICS} | {
            "frames": sc.frames,
            "ignored": run.ignored,
            "fps": round(run.fps, 1),
        }
        per_seed.append(SeedResult(seed, run.frames, run.fps, figures))
        pooled_samples += run.samples(samples)
        pooled_frames += run.frames
        conditions.update(json.loads((path / "manifest.json").read_text()).get("sequence_conditions", {}))
        log(f"seed {seed}: " + " ".join(f"{m}={figures[m]:.3f}" for m in METRICS))
    if frames_out is not None:
        frames_out.extend(pooled_frames)
    return {
        "threshold": round(threshold, 4),
        "threshold_chosen_on": chosen_on,
        "dont_care": dont_care,
        "seeds": list(seeds),
        "frames_per_seed": count,
        "summary": summarise(per_seed),
        "per_seed": [{"seed": r.seed, **{k: round(v, 4) for k, v in r.figures.items()}} for r in per_seed],
        "breakdown": breakdown(pooled_samples, pooled_frames, threshold, conditions),
    }
