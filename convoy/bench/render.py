"""Renderer speed and memory: 320×240 frames of a follower seeing its leader, all effects on.

``convoy bench render --format json`` → ``{"render_fps", "render_ms_p50", "render_ms_p95",
"render_rss_mb", "render_rss_start_mb", "frames", ...}``. The world is stepped between frames (leader and
follower swim straight on at 0.5 m/s in the current, the leader's flippers beating), and every frame
goes through the whole image formation including JPEG. OpenCV and BLAS are held to one thread so
the figure is per core; RSS is read after a 100-frame warm-up and again after the last frame.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from convoy.bench.stats import percentile
from convoy.settings import ConfigError
from convoy.sim.settings import BACKGROUNDS, WATER_TYPES, SimulationSettings
from convoy.sim.world import RobotSpec, World
from convoy.types import Command


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", type=int, default=10_000, help="frames to render (default 10000)")
    p.add_argument("--water", default="II", help="Jerlov water type (default II)")
    p.add_argument("--background", default="reef", help="seafloor, reef, open or surface (default reef)")
    p.add_argument("--seed", type=int, default=0)


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def run(args: argparse.Namespace) -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cv2

    if args.frames < 1:
        raise ConfigError(f"--frames must be ≥ 1, got {args.frames}")
    if args.water not in WATER_TYPES:
        raise ConfigError(f"--water must be one of {', '.join(WATER_TYPES)}, got {args.water!r}")
    if args.background not in BACKGROUNDS:
        raise ConfigError(f"--background must be one of {', '.join(BACKGROUNDS)}, got {args.background!r}")
    cv2.setNumThreads(1)
    sim = SimulationSettings(
        seed=args.seed, water=args.water, background=args.background, depth_m=5.0, floor_depth_m=8.0
    )
    world = World(sim, [RobotSpec("aqua-0", 0, "leader"), RobotSpec("aqua-1", 1)])
    follow = Command(forward=0.5)  # both swim straight on, so the leader stays in view
    in_view = 0
    times = []
    rss_start = None
    for k in range(args.frames + 100):
        if k == 100:
            rss_start = _rss_mb()
        world.step({"aqua-0": follow, "aqua-1": follow}, 1 / 15)
        t0 = time.perf_counter()
        view = world.render("aqua-1")
        dt = time.perf_counter() - t0
        if k >= 100:
            times.append(dt)
            in_view += view.ahead("aqua-0") is not None
    ts = np.array(times)
    return {
        "render_fps": round(float(len(ts) / ts.sum()), 1),
        "render_ms_p50": round(percentile(ts, 50) * 1e3, 2),
        "render_ms_p95": round(percentile(ts, 95) * 1e3, 2),
        "render_rss_mb": round(_rss_mb(), 1),
        "render_rss_start_mb": round(float(rss_start), 1),
        "frames": len(ts),
        "in_view_fraction": round(in_view / len(ts), 3),
        "width": 320,
        "height": 240,
        "water": args.water,
        "background": args.background,
    }
