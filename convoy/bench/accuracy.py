"""Detector accuracy by the protocol: mean, worst seed and 95% interval over unseen first-person sets.

``convoy bench accuracy --detector reduced_yolo`` renders (once, then cached under ``--cache``) the
validation set the threshold is chosen on and the K test sets, and scores the detector, or the
detector and a box tracker (``--tracker kalman``), at that fixed threshold (:mod:`convoy.eval.protocol`).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from convoy.data.sample import DatasetError
from convoy.eval.detection import DONT_CARE_RULES, read_robot_free, tracker_factory
from convoy.eval.metrics import MIN_PRECISION
from convoy.eval.protocol import TEST_SEEDS, VALIDATION_SEED, score_protocol
from convoy.perception.detector import create
from convoy.perception.registry import DETECTORS, TRACKERS
from convoy.perception.settings import DetectorSettings
from convoy.settings import UsageError, usage_errors


def seed_list(text: str) -> list[int]:
    try:
        if "-" in text:
            a, b = (int(x) for x in text.split("-", 1))
            seeds = list(range(a, b + 1))
        else:
            seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A-B or a comma-separated list of seeds, got {text!r}") from None
    if not seeds:
        raise argparse.ArgumentTypeError(f"no seeds in {text!r}")
    return seeds


def _fraction(text: str, what: str, zero: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan  # refused below with the same message
    if not (0.0 <= value <= 1.0 and (zero or value > 0.0)):
        raise argparse.ArgumentTypeError(f"expected {what} in {'[' if zero else '('}0, 1], got {text!r}")
    return value


def precision_floor(text: str) -> float:
    """``--min-precision``'s value: a share in (0, 1]."""
    return _fraction(text, "a precision", zero=False)


def share(text: str) -> float:
    """A share in [0, 1] from the command line (``--max-fire-rate``)."""
    return _fraction(text, "a share", zero=True)


def add_scoring_rules(p: argparse.ArgumentParser) -> None:
    """``--dont-care``, and ``--robot-free`` with ``--max-fire-rate`` (``convoy eval``, ``convoy bench accuracy``,
    ``convoy compare``; :func:`scoring_rules` reads them)."""
    p.add_argument(
        "--dont-care",
        choices=DONT_CARE_RULES,
        default="ignore",
        help="a detection on a robot only partly in view: counts in no figure (ignore, the default) "
        "or as on a robot-free frame (robot-free, the rule before don't-care labels)",
    )
    p.add_argument(
        "--robot-free",
        type=Path,
        action="append",
        default=None,
        help="a robot-free validation set (repeat for several, pooled): with --max-fire-rate, the chosen "
        "threshold is raised until at most that share of its frames fire",
    )
    p.add_argument(
        "--max-fire-rate", type=share, default=None, help="the share (0-1) of --robot-free frames allowed to fire"
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--detector", default="reduced_yolo", choices=list(DETECTORS))
    p.add_argument("--weights", type=Path, default=None, help="weights file (default: the shipped ones)")
    p.add_argument("--backend", choices=("onnx", "torch"), default="onnx")
    p.add_argument("--tracker", choices=("none", *TRACKERS), default="none", help="score through this box tracker")
    p.add_argument(
        "--seeds", type=seed_list, default=list(TEST_SEEDS), help="test seeds, A-B or a,b,c (default: 3000-3007)"
    )
    p.add_argument("--threshold-seed", type=int, default=VALIDATION_SEED, help="validation seed for the threshold")
    p.add_argument("--threshold", type=float, default=None, help="a fixed threshold instead of choosing one")
    p.add_argument(
        "--min-precision",
        type=precision_floor,
        default=MIN_PRECISION,
        help="the precision the threshold must reach on the validation seed (default 0.95, the paper's)",
    )
    add_scoring_rules(p)
    p.add_argument("--count", type=int, default=1500, help="frames per set (sequences of 150)")
    p.add_argument("--cache", type=Path, default=Path("runs/protocol"), help="where the rendered sets are kept")


def scoring_rules(args: argparse.Namespace) -> dict:
    """:func:`add_scoring_rules`' options as :func:`~convoy.eval.protocol.score_protocol` takes them, the
    robot-free sets read; a ``UsageError`` when one comes without the other or a set is bad."""
    if (args.robot_free is None) != (args.max_fire_rate is None):
        raise UsageError("--robot-free and --max-fire-rate go together")
    with usage_errors(DatasetError):
        robot_free = read_robot_free(args.robot_free or [])
    return {"dont_care": args.dont_care, "robot_free": robot_free, "max_fire_rate": args.max_fire_rate}


def check_protocol_args(args: argparse.Namespace) -> None:
    """``--count`` holds a sequence and ``--threshold-seed`` is not a test seed, else a ``UsageError``."""
    if args.count < 150:
        raise UsageError(f"--count must be ≥ 150 (one sequence), got {args.count}")
    if args.threshold_seed in args.seeds:
        raise UsageError(f"--threshold-seed {args.threshold_seed} is one of the test --seeds")


def run(args: argparse.Namespace) -> dict:
    check_protocol_args(args)
    rules = scoring_rules(args)
    settings = DetectorSettings(
        name=args.detector, weights=str(args.weights or ""), backend=args.backend, threads=1, confidence=0.0
    )
    with usage_errors(ValueError):
        detector = create(settings, Path.cwd())
    result = score_protocol(
        detector,
        args.cache,
        seeds=args.seeds,
        threshold_seed=args.threshold_seed,
        count=args.count,
        tracker=tracker_factory(args.tracker),
        threshold=args.threshold,
        min_precision=args.min_precision,
        log=lambda m: print(f"convoy bench accuracy: {m}", file=sys.stderr, flush=True),
        **rules,
    )
    return {"detector": args.detector, "tracker": args.tracker, "backend": args.backend, **result}
