"""Box tracker on real diver trajectories with dropouts, noise and inserted gaps (mean IoU in gaps).

The trajectories (``--data``; default ``$CONVOY_DIVER_TRAJECTORIES``, else
``../shared/data/diver-trajectories`` from the current directory; 320×240 px boxes of divers filmed from an
underwater robot, IRVLab, MIT licence) are real target motion as a robot's camera saw it. Each
target's boxes become detections with noise added (centre ``noise`` box sizes, log size ``noise``),
30 % of them dropped at random, and gaps of 0.2–2 s (no detection at all) inserted between visible
stretches of 1–3 s. Every tracker named in ``--trackers`` sees the same detections; its output box
is scored against the true box by IoU. The figures: mean IoU during the inserted gaps, by gap
length, for each tracker (``kalman`` against ``hold``, which keeps the last detection) and for
two predictors that see the true boxes (``true_last``, ``true_velocity``: :func:`_ceilings`), the mean
IoU over all annotated frames, and the longest time any tracker reported a box after its last
detection (the contract is ≤ ``drop_after_s``; a 3 s blackout ends each target to check it).

The Kalman tracker is given the train split's long-run box as its set point (``--set-point
train``: what the filming robot kept the divers about; ``none`` for no reversion). ``--fit``
estimates the motion settings on the train split by maximum likelihood of the innovations
(:mod:`convoy.bench.tracker_fit`) and then reports the fitted tracker on ``--split``.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import statistics
import sys
from collections import defaultdict
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from convoy.bench.tracker_fit import MOTION_KEYS, Sequences
from convoy.bench.tracker_fit import fit as fit_motion
from convoy.perception.settings import TrackerSettings
from convoy.perception.tracker import KalmanBoxTracker, create_tracker, focal_from_fov
from convoy.settings import UsageError, apply_overrides, build
from convoy.types import Box, Detection

IMAGE_SIZE = (320, 240)
GAP_BINS = ((0.2, 0.5), (0.5, 1.0), (1.0, 1.5), (1.5, 2.0))
CHI2_95_4DOF = 9.4877
"""95 % quantile of the χ² distribution with 4 degrees of freedom (the NIS bound)."""
DATA_ENV = "CONVOY_DIVER_TRAJECTORIES"
DEFAULT_DATA = Path("..") / "shared" / "data" / "diver-trajectories"
"""Where ``--data`` defaults to when ``$CONVOY_DIVER_TRAJECTORIES`` is unset: relative to the current directory."""


def load_trajectories(path: Path) -> dict[int, dict[int, Box]]:
    """One trajectory file: ``{target_id: {frame: Box}}``, boxes normalised by 320×240."""
    out: dict[int, dict[int, Box]] = defaultdict(dict)
    W, H = IMAGE_SIZE
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 6:
            raise ValueError(f"{path}:{lineno}: expected 'frame id xmin ymin xmax ymax', got {line!r}")
        frame, tid = int(parts[0]), int(parts[1])
        x0, y0, x1, y1 = (float(v) for v in parts[2:])
        box = Box.from_xyxy(x0 / W, y0 / H, x1 / W, y1 / H)
        if box.w > 0 and box.h > 0:
            out[tid][frame] = box
    return dict(out)


@dataclass(frozen=True)
class Scenario:
    """How detections are made from the true boxes."""

    fps: float = 30.0
    drop: float = 0.3
    noise: float = 0.03
    visible_s: tuple[float, float] = (1.0, 3.0)
    gap_s: tuple[float, float] = (0.2, 2.0)
    warmup_s: float = 1.0
    tail_blackout_s: float = 3.0


def _schedule(frames: Sequence[int], sc: Scenario, rng: random.Random) -> dict[int, float]:
    """Frames inside inserted gaps, mapped to the length (s) of their gap."""
    start, end = frames[0], frames[-1]
    out: dict[int, float] = {}
    f = start + int(sc.warmup_s * sc.fps)
    while f < end:
        f += int(rng.uniform(*sc.visible_s) * sc.fps)
        length = rng.uniform(*sc.gap_s)
        n = max(1, int(round(length * sc.fps)))
        for k in range(f, min(f + n, end + 1)):
            out[k] = n / sc.fps
        f += n
    return out


def _noisy(box: Box, sc: Scenario, rng: random.Random) -> Box:
    return Box(
        box.cx + rng.gauss(0, sc.noise) * box.w,
        box.cy + rng.gauss(0, sc.noise) * box.h,
        box.w * math.exp(rng.gauss(0, sc.noise)),
        box.h * math.exp(rng.gauss(0, sc.noise)),
    )


def synthesise(
    boxes: dict[int, Box], scenario: Scenario, seed: str
) -> tuple[dict[int, float], dict[int, list[Detection]], set[int]]:
    """The detections the trackers see for one target's true ``boxes``: ``(gaps, detections, dropped)``.

    ``gaps`` maps the frames of inserted gaps to their gap's length, ``detections`` the other
    annotated frames not ``dropped`` at random to a one-box list (noise added, clipped to the image,
    confidence 0.9). The same ``seed`` string gives the same detections.
    """
    rng = random.Random(seed)
    frames = sorted(boxes)
    gaps = _schedule(frames, scenario, rng)
    dets: dict[int, list[Detection]] = {}
    dropped: set[int] = set()
    for f in range(frames[0], frames[-1] + 1):
        box = boxes.get(f)
        if box is None or f in gaps:
            continue
        if rng.random() < scenario.drop:
            dropped.add(f)
            continue
        dets[f] = [Detection(_noisy(box, scenario, rng).clipped(), 0.9)]
    return gaps, dets, dropped


def _targets(paths: Iterable[Path], scenario: Scenario, seeds: Sequence[int]) -> Iterator[tuple[dict[int, Box], tuple]]:
    """Every target of two seconds or more in every file, once per seed: its true boxes and what
    :func:`synthesise` makes of them."""
    for path in sorted(paths):
        for tid, boxes in sorted(load_trajectories(path).items()):
            if len(boxes) < scenario.fps * 2:
                continue
            for seed in seeds:
                yield boxes, synthesise(boxes, scenario, f"{path.name}/{tid}/{seed}")


def detection_sequences(paths: Iterable[Path], scenario: Scenario, seeds: Sequence[int]) -> list[dict[int, Box]]:
    """Every target's detected boxes by frame (:func:`synthesise`), as the benchmark makes them."""
    return [{f: d[0].box for f, d in dets.items()} for _, (_, dets, _) in _targets(paths, scenario, seeds)]


def set_point(paths: Iterable[Path]) -> Box:
    """The long-run box of the trajectories in ``paths``: median centre, median scale (√area).

    What the Kalman tracker's levels revert to on these data (the train split's, in the benchmark):
    the robot that filmed the divers kept them about there, as a follower's servo keeps its target
    at the set point it is given in the agent.
    """
    cx, cy, scale = [], [], []
    for path in sorted(paths):
        for boxes in load_trajectories(path).values():
            for b in boxes.values():
                cx.append(b.cx)
                cy.append(b.cy)
                scale.append(0.5 * math.log(b.w * b.h))
    if not cx:
        raise ValueError("no boxes to take a set point from")
    side = math.exp(statistics.median(scale))
    return Box(statistics.median(cx), statistics.median(cy), side, side)


CEILINGS = ("true_last", "true_velocity")
"""Gap figures of two predictors that see the TRUE boxes, as no tracker can (:func:`_ceilings`)."""


def _gap_bin(length_s: float) -> tuple[float, float] | None:
    """The bin of :data:`GAP_BINS` a gap of ``length_s`` falls in (the last bin includes its end), or None."""
    return next(
        ((lo, hi) for lo, hi in GAP_BINS if lo <= length_s < hi or (hi == GAP_BINS[-1][1] and length_s == hi)), None
    )


def _ceilings(
    boxes: dict[int, Box], gaps: dict[int, float], dets: dict[int, list[Detection]], fps: float, drop_after_s: float
) -> Iterator[tuple[str, tuple[float, float], float]]:
    """``(ceiling, gap bin, IoU)`` for each gap frame: two predictors that know the true boxes up to the last detection.

    ``true_last`` holds the true box of the last detected frame (a perfect denoiser that does not
    predict motion); ``true_velocity`` moves it on at the true box's mean velocity (centre and log
    size) over the ten frames before. Like ``hold``, both report nothing ``drop_after_s`` after the
    last detection. How far ``hold`` is below ``true_last`` is what any estimate of the box at the
    last detection can gain; ``true_velocity`` against ``true_last`` is what extrapolating the
    target's own motion gains.
    """
    last = None
    for f in range(min(boxes), max(boxes) + 1):
        if f in dets:
            last = f
        truth = boxes.get(f)
        key = _gap_bin(gaps[f]) if f in gaps else None
        if key is None or truth is None or last is None:
            continue
        dt = (f - last) / fps
        held, before = boxes[last], boxes.get(last - 10)
        moved = held
        if before is not None:
            k = dt * fps / 10
            moved = Box(
                held.cx + (held.cx - before.cx) * k,
                held.cy + (held.cy - before.cy) * k,
                held.w * (held.w / before.w) ** k,
                held.h * (held.h / before.h) ** k,
            )
        for name, box in zip(CEILINGS, (held, moved.clipped()), strict=True):
            yield name, key, box.iou(truth) if dt <= drop_after_s else 0.0


def evaluate(
    paths: Iterable[Path],
    trackers: dict[str, TrackerSettings],
    scenario: Scenario = Scenario(),
    seeds: Sequence[int] = (0, 1, 2),
    set_point: Box | None = None,
) -> dict:
    """Run every tracker over every target of every file; the figures described in the module doc.

    ``set_point`` is given to the trackers (:func:`~convoy.perception.tracker.create_tracker`); the
    ceilings drop their box after the first tracker's ``drop_after_s``.
    """

    gap_iou: dict[str, dict[tuple[float, float], list[float]]] = {n: defaultdict(list) for n in trackers}
    all_iou: dict[str, list[float]] = {n: [] for n in trackers}
    drop_iou: dict[str, list[float]] = {n: [] for n in trackers}
    det_iou: dict[str, list[float]] = {n: [] for n in (*trackers, "detection")}
    nis: dict[str, list[float]] = {n: [] for n in trackers}
    max_after: dict[str, float] = dict.fromkeys(trackers, 0.0)
    ceilings: dict[str, dict[tuple[float, float], list[float]]] = {n: defaultdict(list) for n in CEILINGS}
    drop_after_s = next(iter(trackers.values())).drop_after_s
    targets = 0
    for boxes, (gaps, dets, dropped) in _targets(paths, scenario, seeds):
        frames = sorted(boxes)
        targets += 1
        det_iou["detection"].extend(dets[f][0].box.iou(boxes[f]) for f in sorted(dets))
        for name, key, iou in _ceilings(boxes, gaps, dets, scenario.fps, drop_after_s):
            ceilings[name][key].append(iou)
        tail = int(scenario.tail_blackout_s * scenario.fps)
        for name, ts in trackers.items():
            tr = create_tracker(ts, focal=focal_from_fov(74.0, 4 / 3), set_point=set_point)  # no own rates
            if isinstance(tr, KalmanBoxTracker):
                tr.nis = nis[name]
            last_det_t = None
            for f in range(frames[0], frames[-1] + 1 + tail):
                t = f / scenario.fps
                d = dets.get(f, [])
                track = tr.update(d, t)
                if d:
                    last_det_t = t
                if track is not None and last_det_t is not None:
                    max_after[name] = max(max_after[name], t - last_det_t)
                truth = boxes.get(f)
                if truth is None or f > frames[-1]:
                    continue
                iou = track.box.clipped().iou(truth) if track is not None else 0.0
                all_iou[name].append(iou)
                if f in gaps:
                    if (key := _gap_bin(gaps[f])) is not None:
                        gap_iou[name][key].append(iou)
                elif f in dropped:
                    drop_iou[name].append(iou)
                elif d:
                    det_iou[name].append(iou)

    def mean(v: list[float]) -> float:
        return round(sum(v) / len(v), 4) if v else float("nan")

    rows = []
    for lo, hi in GAP_BINS:
        row: dict = {"gap_s": f"{lo}-{hi}", "frames": len(gap_iou[next(iter(trackers))][(lo, hi)])}
        for name in trackers:
            row[name] = mean(gap_iou[name][(lo, hi)])
        for name in CEILINGS:
            row[name] = mean(ceilings[name][(lo, hi)])
        rows.append(row)
    return {
        "targets_x_seeds": targets,
        "fps": scenario.fps,
        "gap_iou": rows,
        "gap_iou_all": {n: mean([v for b in gap_iou[n].values() for v in b]) for n in trackers},
        "gap_iou_all_ceilings": {n: mean([v for b in ceilings[n].values() for v in b]) for n in CEILINGS},
        "dropped_frame_iou": {n: mean(drop_iou[n]) for n in trackers},
        "all_frame_iou": {n: mean(all_iou[n]) for n in trackers},
        "detected_frame_iou": {n: mean(v) for n, v in det_iou.items()},
        "nis_within_95": {n: mean([float(v <= CHI2_95_4DOF) for v in nis[n]]) for n in trackers if nis[n]},
        "max_box_after_last_detection_s": {n: round(max_after[n], 4) for n in trackers},
    }


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        help=f"the diver-trajectories folder (default: ${DATA_ENV}, else {DEFAULT_DATA} from the current directory)",
    )
    p.add_argument("--split", choices=("valid", "train"), default="valid")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate assumed for the files (unstated by the source)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--drop", type=float, default=0.3, help="fraction of detections dropped at random")
    p.add_argument("--noise", type=float, default=0.03, help="detection noise, in box sizes (centre) and log size")
    p.add_argument("--trackers", default="kalman,hold", help="comma-separated tracker names")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a tracker setting")
    p.add_argument(
        "--fit",
        action="store_true",
        help="fit the filter's motion settings on the train split (maximum likelihood of the innovations over "
        "--fit-seeds seeds, starting from the --set values), then report the fitted settings on --split",
    )
    p.add_argument(
        "--set-point",
        choices=("train", "none"),
        default="train",
        help="where the Kalman tracker's levels revert to: the train split's long-run box, or nowhere",
    )
    p.add_argument("--fit-seeds", type=int, default=1, help="--fit: seeds of train detections to fit on")
    p.add_argument(
        "--fit-keys",
        default=",".join(MOTION_KEYS),
        help="--fit: the comma-separated motion settings to fit (the others keep their --set values)",
    )
    p.add_argument(
        "--horizon-weighted",
        action="store_true",
        help="--fit: weigh each detection by the frames it was predicted over (long gaps count as often as "
        "the tracker reports boxes in them)",
    )
    p.add_argument("--max-evals", type=int, default=400, help="--fit: likelihood evaluations (Nelder-Mead)")
    p.add_argument("--jump-prob", type=float, default=0.04, help="--fit: starting probability of a jump per detection")


def _paths(args: argparse.Namespace, split: str) -> list[Path]:
    folder = (args.data or Path(os.environ.get(DATA_ENV) or DEFAULT_DATA)) / split
    paths = sorted(folder.glob("*.txt"))
    if not paths:
        raise UsageError(f"no trajectory files in {folder} (pass --data or set ${DATA_ENV})")
    return paths


def run(args: argparse.Namespace) -> dict:
    paths = _paths(args, args.split)
    base = build(TrackerSettings, apply_overrides({}, args.set), source="--set")
    sc = Scenario(fps=args.fps, drop=args.drop, noise=args.noise)
    target = set_point(_paths(args, "train")) if args.set_point == "train" else None
    fitted = None
    if args.fit:
        if not 0 < args.jump_prob < 1 or args.max_evals < 1 or args.fit_seeds < 1:
            raise UsageError("--jump-prob must be in (0, 1), --max-evals and --fit-seeds ≥ 1")
        keys = tuple(k for k in args.fit_keys.split(",") if k)
        unknown = sorted(set(keys) - set(MOTION_KEYS))
        if unknown or not keys:
            raise UsageError(f"--fit-keys must name some of {', '.join(MOTION_KEYS)}, got {args.fit_keys!r}")
        seqs = Sequences.of(detection_sequences(_paths(args, "train"), sc, range(args.fit_seeds)), sc.fps)
        base, jump, info = fit_motion(
            base,
            seqs,
            target,
            keys=keys,
            jump_prob=args.jump_prob,
            horizon_weighted=args.horizon_weighted,
            max_evals=args.max_evals,
            log=lambda line: print(f"convoy bench tracker --fit: {line}", file=sys.stderr, flush=True),
        )
        fitted = {"settings": {k: round(getattr(base, k), 4) for k in keys}, "jump_prob": round(jump, 5), **info}
    trackers = {name: replace(base, name=name) for name in args.trackers.split(",") if name}
    result = evaluate(paths, trackers, sc, seeds=range(args.seeds), set_point=target)
    result["set_point"] = (
        None
        if target is None
        else {"cx": round(target.cx, 4), "cy": round(target.cy, 4), "area": round(target.area, 4)}
    )
    result["split"] = args.split
    if fitted is not None:
        result["fitted"] = fitted
    return result
