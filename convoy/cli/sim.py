"""``convoy sim --topology T --duration S``: the convoy in one process, lockstep, faster than real time."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

from convoy.config import load_topology
from convoy.eval.simulate import simulate, trace_record
from convoy.settings import ConfigError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--topology", type=Path, required=True)
    p.add_argument("--duration", type=float, default=120.0, help="simulated seconds")
    p.add_argument("--seed", type=int, default=None, help="override the topology's simulation seed")
    p.add_argument(
        "--detector",
        default=None,
        help="override every follower's detector (a registry name, or 'oracle': true box + noise, for development)",
    )
    p.add_argument(
        "--feed-forward",
        choices=("config", "on", "off"),
        default="config",
        help="use the robot ahead's state on top of vision (default: as each robot's config says)",
    )
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument(
        "--workers",
        type=int,
        default=0,
        metavar="N",
        help="render and detect the followers' frames in N processes (same figures; 0: all in this one)",
    )
    p.add_argument("--format", choices=("json", "table"), default="table")
    p.add_argument(
        "--report-every",
        type=float,
        default=None,
        metavar="S",
        help="every S ≥ 1 simulated seconds (on the whole second), one JSON line of the figures so far on stderr",
    )
    p.add_argument(
        "--trace",
        type=Path,
        default=None,
        metavar="FILE",
        help="write one JSON line per follower frame (truth, detection, track, what the track is on, command)",
    )


def run(args: argparse.Namespace) -> int:
    if not args.duration > 0:
        raise ConfigError(f"--duration must be > 0, got {args.duration}")
    if args.workers < 0:
        raise ConfigError(f"--workers must be ≥ 0, got {args.workers}")
    topo = load_topology(args.topology, args.set)
    ff = {"config": None, "on": True, "off": False}[args.feed_forward]
    every = args.report_every
    if every is not None and not every >= 1:
        raise ConfigError(f"--report-every must be ≥ 1 (s; figures are taken once a simulated second), got {every}")
    t0 = time.perf_counter()
    progress = None
    if every is not None:
        next_report = [every]

        def progress(t: float, followers) -> None:  # called once per simulated second
            if t + 1e-9 >= next_report[0]:
                while next_report[0] <= t + 1e-9:
                    next_report[0] += every
                line = {"t": round(t), "wall_s": round(time.perf_counter() - t0, 1), "followers": followers()}
                print(json.dumps(line), file=sys.stderr, flush=True)

    elif args.format == "table" and sys.stderr.isatty():

        def progress(t: float, followers) -> None:
            print(f"\r  simulated {t:6.0f} / {args.duration:.0f} s", end="", file=sys.stderr, flush=True)

    with contextlib.ExitStack() as stack:
        trace = None
        if args.trace is not None:
            try:
                out = stack.enter_context(args.trace.open("w"))
            except OSError as exc:
                raise ConfigError(f"--trace: cannot write {args.trace}: {exc.strerror}") from exc

            def trace(frame) -> None:
                out.write(json.dumps(trace_record(frame)) + "\n")

        result = simulate(
            topo,
            args.duration,
            detector=args.detector,
            seed=args.seed,
            feed_forward=ff,
            progress=progress,
            trace=trace,
            workers=args.workers,
        )
    result["wall_s"] = round(time.perf_counter() - t0, 2)
    result["realtime_factor"] = round(result["duration_s"] / result["wall_s"], 2)
    if args.format == "json":
        print(json.dumps(result))
        return 0
    print(
        f"\n{result['topology']}: {result['duration_s']:.0f} s simulated in {result['wall_s']:.0f} s "
        f"({result['realtime_factor']}× real time), detector {result['detector']}, seed {result['seed']}"
    )
    cols = (
        "id",
        "in_view",
        "max_gap_s",
        "tracks",
        "mean_track_s",
        "longest_track_s",
        "mean_distance_m",
        "min_distance_m",
        "area_error_rms",
    )
    print("  ".join(f"{c:>15}" for c in cols))
    for f in result["followers"]:
        print("  ".join(f"{f[c]!s:>15}" for c in cols))
    return 0
