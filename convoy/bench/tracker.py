"""Box tracker on real diver trajectories with dropouts, noise and inserted gaps (mean IoU in gaps).

The trajectories (``--data``; default ``$CONVOY_DIVER_TRAJECTORIES``, else
``../shared/data/diver-trajectories`` from the current directory; 320×240 px boxes of divers filmed from an
underwater robot, IRVLab, MIT licence) are real target motion as a robot's camera saw it. Each
target's boxes become detections with noise added (centre ``noise`` box sizes, log size ``noise``),
30 % of them dropped at random, and gaps of 0.2–2 s (no detection at all) inserted between visible
stretches of 1–3 s. Every tracker named in ``--trackers`` sees the same detections; its output box
is scored against the true box by IoU. The figures: mean IoU during the inserted gaps, by gap
length, for each tracker (``kalman`` against ``hold``, which keeps the last detection), the mean
IoU over all annotated frames, and the longest time any tracker reported a box after its last
detection (the contract is ≤ ``drop_after_s``; a 3 s blackout ends each target to check it).
"""

from __future__ import annotations

import argparse
import math
import os
import random
import sys
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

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


def evaluate(
    paths: Iterable[Path],
    trackers: dict[str, TrackerSettings],
    scenario: Scenario = Scenario(),
    seeds: Sequence[int] = (0, 1, 2),
) -> dict:
    """Run every tracker over every target of every file; the figures described in the module doc."""

    gap_iou: dict[str, dict[tuple[float, float], list[float]]] = {n: defaultdict(list) for n in trackers}
    all_iou: dict[str, list[float]] = {n: [] for n in trackers}
    drop_iou: dict[str, list[float]] = {n: [] for n in trackers}
    det_iou: dict[str, list[float]] = {n: [] for n in (*trackers, "detection")}
    nis: dict[str, list[float]] = {n: [] for n in trackers}
    max_after: dict[str, float] = dict.fromkeys(trackers, 0.0)
    targets = 0
    for path in sorted(paths):
        for tid, boxes in sorted(load_trajectories(path).items()):
            frames = sorted(boxes)
            if len(frames) < scenario.fps * 2:
                continue
            for seed in seeds:
                targets += 1
                rng = random.Random(f"{path.name}/{tid}/{seed}")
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
                det_iou["detection"].extend(dets[f][0].box.iou(boxes[f]) for f in sorted(dets))
                tail = int(scenario.tail_blackout_s * scenario.fps)
                for name, ts in trackers.items():
                    tr = create_tracker(ts, focal=focal_from_fov(74.0, 4 / 3))  # no own rates here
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
                            for lo, hi in GAP_BINS:
                                if lo <= gaps[f] < hi or (hi == GAP_BINS[-1][1] and gaps[f] == hi):
                                    gap_iou[name][(lo, hi)].append(iou)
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
        rows.append(row)
    return {
        "targets_x_seeds": targets,
        "fps": scenario.fps,
        "gap_iou": rows,
        "gap_iou_all": {n: mean([v for b in gap_iou[n].values() for v in b]) for n in trackers},
        "dropped_frame_iou": {n: mean(drop_iou[n]) for n in trackers},
        "all_frame_iou": {n: mean(all_iou[n]) for n in trackers},
        "detected_frame_iou": {n: mean(v) for n, v in det_iou.items()},
        "nis_within_95": {n: mean([float(v <= CHI2_95_4DOF) for v in nis[n]]) for n in trackers if nis[n]},
        "max_box_after_last_detection_s": {n: round(max_after[n], 4) for n in trackers},
    }


FIT_KEYS = (
    "pos_level_std",
    "pos_dev_std",
    "pos_tau_s",
    "size_level_std",
    "size_dev_std",
    "size_tau_s",
    "meas_pos_std",
    "meas_size_std",
)
"""The noise settings ``--fit`` searches (the filter's; the gates and lifetimes are policy)."""


def score(result: dict, name: str = "kalman") -> float:
    """What ``--fit`` maximises: mean IoU in gaps + over all frames + on frames with a detection."""
    return result["gap_iou_all"][name] + result["all_frame_iou"][name] + result["detected_frame_iou"][name]


def fit(
    paths: Sequence[Path],
    base: TrackerSettings,
    scenario: Scenario,
    seeds: Sequence[int],
    rounds: int = 3,
    log: Callable[[str], None] | None = None,
) -> tuple[TrackerSettings, float]:
    """Coordinate search of :data:`FIT_KEYS` in log steps (×/÷ 2, then 1.41, then 1.19), scored by :func:`score`."""
    best = base
    best_score = score(evaluate(paths, {"kalman": best}, scenario, seeds))
    for r in range(rounds):
        step = 2.0 ** (1.0 / 2**r)
        for key in FIT_KEYS:
            for factor in (step, 1.0 / step):
                while True:
                    cand = replace(best, **{key: getattr(best, key) * factor})
                    sc = score(evaluate(paths, {"kalman": cand}, scenario, seeds))
                    if log is not None:
                        log(f"round {r} {key}={getattr(cand, key):.4g}: {sc:.4f} (best {best_score:.4f})")
                    if sc <= best_score:
                        break
                    best, best_score = cand, sc
    return best, best_score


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
        help="fit the filter's noise settings on the train split (coordinate search scored by the benchmark, "
        "--seeds seeds from the --set values), then report the fitted settings on --split",
    )
    p.add_argument("--rounds", type=int, default=3, help="--fit: rounds of the coordinate search")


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
    fitted = None
    if args.fit:
        base, train_score = fit(
            _paths(args, "train"),
            base,
            sc,
            range(args.seeds),
            args.rounds,
            log=lambda line: print(f"convoy bench tracker --fit: {line}", file=sys.stderr, flush=True),
        )
        fitted = {"settings": {k: round(getattr(base, k), 4) for k in FIT_KEYS}, "train_score": round(train_score, 4)}
    trackers = {name: replace(base, name=name) for name in args.trackers.split(",") if name}
    result = evaluate(paths, trackers, sc, seeds=range(args.seeds))
    result["split"] = args.split
    if fitted is not None:
        result["fitted"] = fitted
    return result
