"""``convoy dataset``: generate synthetic labelled datasets with the simulator's renderer, or inspect one."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from convoy.data.convoy_views import generate_convoy_views
from convoy.data.generate import CONDITIONS, HEADINGS, KINDS, conditions_named, generate
from convoy.data.reader import detect_format, read_dataset
from convoy.data.sample import DatasetError
from convoy.settings import UsageError, usage_errors
from convoy.sim.settings import APPEARANCES


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    g = sub.add_parser(
        "generate", help="render a dataset (YOLO layout + manifest.json; first-person also MOTChallenge)"
    )
    g.add_argument(
        "--kind",
        required=True,
        choices=("third-person", "overlay", "first-person", "convoy"),
        help="convoy: followers' frames from a lockstep convoy, every visible robot labelled",
    )
    g.add_argument("--count", required=True, type=int, help="number of images")
    g.add_argument("--seed", required=True, type=int)
    g.add_argument("--out", required=True, type=Path)
    g.add_argument(
        "--conditions",
        choices=tuple(CONDITIONS),
        default=None,
        help="water/light/appearance table (default: test for first-person, train otherwise; "
        "train-wide: training's, with water from the continuum between the Jerlov types)",
    )
    g.add_argument(
        "--appearance",
        action="append",
        default=None,
        choices=APPEARANCES,
        help="draw only these robot appearances (repeatable; default: the conditions' table)",
    )
    g.add_argument(
        "--range-m",
        default=None,
        metavar="MIN,MAX",
        help="third-person: the robot's range from the camera, m (default 0.8,8; 0.6,1.2 for close views)",
    )
    g.add_argument(
        "--camera-depth-m",
        default=None,
        metavar="MIN,MAX",
        help="the camera's depth below the surface, m: the light (default: the conditions' table)",
    )
    g.add_argument(
        "--floor-depth-m",
        default=None,
        metavar="MIN,MAX",
        help="the sea floor's depth, m; the camera stays 1 m above it (default: the conditions' table)",
    )
    g.add_argument(
        "--marine-snow", default=None, metavar="MIN,MAX", help="marine snow density (default: the conditions' table)"
    )
    g.add_argument(
        "--negatives",
        default=None,
        type=float,
        metavar="SHARE",
        help="third-person, overlay: the share of robot-free frames, 0–1 (default 0.1)",
    )
    g.add_argument(
        "--heading",
        choices=HEADINGS,
        default=None,
        help="third-person: the robot's heading (default any; behind: facing away, as a follower sees it)",
    )
    g.add_argument("--sequence-length", type=int, default=150, help="first-person frames per sequence")
    g.add_argument("--sequence-seconds", type=float, default=40.0, help="convoy: simulated seconds per convoy")
    g.add_argument("--every", type=int, default=4, help="convoy: keep every N-th camera frame of each follower")
    s = sub.add_parser("info", help="summarise a dataset in any supported format")
    s.add_argument("path", type=Path)


def _only_for(name: str, kind: str, kinds: tuple[str, ...]) -> None:
    """A ``UsageError`` unless ``--kind`` is one of the ``kinds`` that option ``name`` applies to."""
    if kind not in kinds:
        raise UsageError(f"{name} is for --kind {' or '.join(kinds)}, got --kind {kind}")


def _pair(value: str, flag: str, unit: str, kind: str, kinds: tuple[str, ...]) -> tuple[float, float]:
    """``MIN,MAX`` of ``--flag``, for the kinds that draw it from their conditions."""
    name = "--" + flag.replace("_", "-")
    _only_for(name, kind, kinds)
    try:
        lo, hi = (float(v) for v in value.split(","))
    except ValueError:
        raise UsageError(f"{name} must be MIN,MAX{unit}, got {value!r}") from None
    return lo, hi


def run(args: argparse.Namespace) -> int:
    if args.action == "info":
        with usage_errors(DatasetError):
            fmt = detect_format(args.path)
            samples = read_dataset(args.path, fmt)
        with_robot = sum(1 for s in samples if s.boxes)
        seqs = sorted({s.sequence for s in samples if s.sequence})
        print(
            json.dumps(
                {
                    "path": str(args.path),
                    "format": fmt,
                    "images": len(samples),
                    "with_robot": with_robot,
                    "without_robot": len(samples) - with_robot,
                    "sequences": len(seqs),
                }
            )
        )
        return 0

    overrides: dict = {"appearances": tuple(args.appearance)} if args.appearance else {}
    for flag, kinds, unit in (
        ("range_m", ("third-person",), " in metres"),
        ("camera_depth_m", KINDS, " in metres"),  # every kind drawn from a conditions table
        ("floor_depth_m", KINDS, " in metres"),
        ("marine_snow", KINDS, ""),
    ):
        value = getattr(args, flag)
        if value is not None:
            overrides[flag] = _pair(value, flag, unit, args.kind, kinds)
    if args.negatives is not None:
        _only_for("--negatives", args.kind, ("third-person", "overlay"))
        overrides["negatives"] = args.negatives
    if args.heading is not None:
        _only_for("--heading", args.kind, ("third-person",))
        overrides["heading"] = args.heading
    if args.kind == "convoy":
        with usage_errors(ValueError):
            m = generate_convoy_views(
                args.count,
                args.seed,
                args.out,
                args.conditions or "train",
                seconds_per_sequence=args.sequence_seconds,
                every=args.every,
                appearances=tuple(args.appearance or ()),
            )
        print(json.dumps({"out": str(args.out), **{k: m[k] for k in ("images", "sequences", "boxes", "water")}}))
        return 0

    table = args.conditions or ("test" if args.kind == "first-person" else "train")  # generate()'s own default
    with usage_errors(ValueError):
        cond = conditions_named(table, **overrides)
    command = (
        "convoy dataset generate "
        + " ".join(
            f"--{k.replace('_', '-')} {v}"
            for k, v in (
                ("kind", args.kind),
                ("count", args.count),
                ("seed", args.seed),
                ("out", args.out),
                ("conditions", args.conditions),
                ("range_m", args.range_m),
                ("camera_depth_m", args.camera_depth_m),
                ("floor_depth_m", args.floor_depth_m),
                ("marine_snow", args.marine_snow),
                ("negatives", args.negatives),
                ("heading", args.heading),
                ("sequence_length", args.sequence_length),
            )
            if v is not None
        )
        + "".join(f" --appearance {a}" for a in args.appearance or ())
    )
    tty = sys.stderr.isatty()
    step = max(1, args.count // 20)

    def progress(done: int, total: int) -> None:
        if done % step == 0 or done == total:
            print(
                f"\r{done}/{total} images" if tty else f"{done}/{total} images",
                end="" if tty else "\n",
                file=sys.stderr,
                flush=True,
            )

    with usage_errors(ValueError):
        manifest = generate(
            args.kind,
            args.count,
            args.seed,
            args.out,
            cond,
            sequence_length=args.sequence_length,
            command=command,
            progress=progress,
        )
    if tty:
        print(file=sys.stderr)
    print(json.dumps({"out": str(args.out), **manifest["stats"]}))
    return 0
