"""Agent step latency: JPEG decode, detection, tracking and servo on rendered frames, one core.

Renders ``--frames`` follower-camera frames of the robot ahead (the simulator's renderer, robot
1.5–2.2 m ahead at varied bearings), encodes them as the world would (JPEG), then times
``AgentCore.step_encoded`` over ``--steps`` steps cycling through them, after ``--warmup`` steps,
with frame stamps that vary by up to ``--jitter-ms`` about the camera's period (a real camera's
are never on an exact grid, and the tracker's per-step discretisation depends on the step).
The detector is the robot's (the shipped ``robots/aqua-1.toml``: the shipped ReducedYOLO), forced to one thread;
``--detector none`` measures the pipeline without it. Reports p50/p99 of the whole step and of
each stage, in milliseconds (target: step p99 ≤ 8 ms).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import numpy as np

from convoy.agent.build import build_core
from convoy.bench.stats import percentile
from convoy.config import load_robot
from convoy.files import shipped
from convoy.perception.detector import WeightsError, create
from convoy.settings import UsageError
from convoy.sim.geometry import Pose, camera_pose
from convoy.sim.renderer import Renderer, Target, encode_jpeg
from convoy.sim.water import Water


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--robot", type=Path, default=shipped("robots") / "aqua-1.toml", help="robot TOML (default: the shipped aqua-1)"
    )
    p.add_argument("--detector", default="", help="detector name override; 'none' skips detection")
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--warmup", type=int, default=30)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a robot setting")
    p.add_argument(
        "--jitter-ms",
        type=float,
        default=2.0,
        help="frame stamps vary by up to ± this about the camera's period, as a real camera's do (0: exact grid)",
    )


def _frames(cfg, n: int) -> list[bytes]:
    cam = cfg.camera
    renderer = Renderer(cam, Water.of_type("II"), seed=1)
    rng = np.random.default_rng(0)
    out = []
    for k in range(n):
        d = rng.uniform(1.5, 2.2)
        bearing = rng.uniform(-0.3, 0.3)
        me = Pose(x=-d * math.cos(bearing), y=-d * math.sin(bearing), z=-6.0 + rng.uniform(-0.2, 0.2))
        pose = camera_pose(me, cam.mount_offset, cam.mount_pitch_deg)
        r = renderer.render(pose, [Target("ahead", Pose(x=0.0, z=-6.0), cfg.body)], k / cam.rate_hz, rng)
        out.append(r.jpeg if r.jpeg is not None else encode_jpeg(r.image, cam.jpeg_quality))
    return out


def run(args: argparse.Namespace) -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    overrides = list(args.set)
    if args.detector and args.detector != "none":
        overrides.append(f"detector.name={args.detector}")
    overrides.append("detector.threads=1")
    cfg = load_robot(args.robot, overrides)
    detector = _Blind()
    if args.detector != "none":
        try:
            import torch

            torch.set_num_threads(1)
        except ImportError:
            pass

        try:
            detector = create(cfg.detector, base_dir=args.robot.parent)
        except WeightsError as exc:
            raise UsageError(f"{exc} (or measure the rest with --detector none)") from None
    frames = _frames(cfg, args.frames)
    core = build_core(cfg, args.robot.parent, detector=detector)
    core.set_context(True, None)
    dt = 1.0 / cfg.camera.rate_hz
    if not 0.0 <= args.jitter_ms < 500.0 * dt:
        raise UsageError(f"--jitter-ms must be in [0, {500.0 * dt:g}) (half the camera's period), got {args.jitter_ms}")
    # a real camera's frames do not come on an exact grid: stamps jitter by ±jitter_ms (seeded)
    jitter = np.random.default_rng(0).uniform(-1.0, 1.0, args.warmup + args.steps) * args.jitter_ms * 1e-3
    stages: dict[str, list[float]] = {"decode": [], "detect": [], "track": [], "servo": []}
    steps: list[float] = []
    for k in range(args.warmup + args.steps):
        t = k * dt + float(jitter[k])
        t0 = time.perf_counter()
        res = core.step_encoded(frames[k % len(frames)], t, t)
        elapsed = (time.perf_counter() - t0) * 1e3
        if k < args.warmup:
            continue
        steps.append(elapsed)
        for name in stages:
            stages[name].append(res.timings_ms.get(name, 0.0))
    result = {
        "detector": "none" if isinstance(detector, _Blind) else cfg.detector.name,
        "backend": cfg.detector.backend,
        "image": f"{cfg.camera.width}x{cfg.camera.height}",
        "steps": len(steps),
    }
    for name, vals in {"step": steps, **stages}.items():
        result[f"{name}_p50_ms"] = round(percentile(vals, 50), 3)
        result[f"{name}_p99_ms"] = round(percentile(vals, 99), 3)
    return result


class _Blind:
    """``--detector none``: finds nothing, so the rest of the step (decode, track, servo) is measured."""

    def detect(self, image, t: float) -> list:
        return []
