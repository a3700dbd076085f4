"""Convoy views: what followers really see — the robot ahead and, behind it, the rest of the chain.

The third-person, overlay and first-person kinds show one robot per image. A follower in a chain of
N sees up to N − 1 robots nearly in line, often overlapping: a detector that never saw two robots
side by side learns to put one box round both, which halves its IoU exactly when the convoy turns.
This kind runs a simulated convoy in lockstep (the agent core's servo, steered by the true box with
noise and misses so the motion is that of a real closed loop) under conditions drawn per sequence
(water, background, depth, spacing, currents, appearance, chain length), and writes followers'
frames with **every** visible robot labelled, in the YOLO layout with a manifest.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from convoy.agent.build import build_core
from convoy.agent.lockstep import Lockstep
from convoy.config import RobotConfig
from convoy.data.generate import Conditions, conditions_named, visible_box
from convoy.data.yolo import format_label
from convoy.sim.oracle import OracleDetector
from convoy.sim.settings import BodySettings, CameraSettings, CurrentSettings, SimulationSettings
from convoy.sim.world import RobotSpec, World

VERSION = 1


def _labels(view: Any, cond: Conditions, size: tuple[int, int]) -> list:
    """Every visible robot's box, largest (nearest) first."""
    boxes = (visible_box(tr, cond, size) for tr in view.truth.values())
    return sorted((b for b in boxes if b is not None), key=lambda b: -b.area)


def generate_convoy_views(
    count: int,
    seed: int,
    out: Path,
    conditions: str = "train",
    *,
    seconds_per_sequence: float = 40.0,
    every: int = 4,
    appearances: tuple[str, ...] = (),
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Write ``count`` follower frames under ``out`` (``images/``, ``labels/``, ``manifest.json``).

    One sequence is one convoy of 3–5 robots for ``seconds_per_sequence`` simulated seconds; every
    ``every``-th camera frame of each follower is kept. Deterministic by ``seed``.
    """
    if count < 1:
        raise ValueError(f"dataset count must be ≥ 1, got {count}")
    cond = conditions_named(conditions, **({"appearances": tuple(appearances)} if appearances else {}))
    if cond.water_continuum:  # the lockstep world takes a named water type, and these types are the ones to avoid
        raise ValueError(f"convoy views draw named water types; conditions {conditions!r} draw from the continuum")
    out = Path(out)
    if (out / "manifest.json").exists():
        raise ValueError(f"{out}: already holds a dataset (manifest.json); choose another --out")
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    stats: dict[str, Any] = {"images": 0, "boxes": {}, "water": {}, "background": {}}
    seq = 0
    camera = CameraSettings()
    while stats["images"] < count:
        rng = np.random.default_rng([seed, seq])
        n = int(rng.integers(3, 6))
        depth = float(rng.uniform(*cond.camera_depth_m))
        floor = max(depth + 2.0, float(rng.uniform(*cond.floor_depth_m)))
        sim = SimulationSettings(
            seed=int(rng.integers(0, 2**31)),
            water=str(rng.choice(cond.water_types)),
            turbidity=float(rng.uniform(0.7, 1.3)),
            depth_m=depth,
            floor_depth_m=floor,
            background=str(rng.choice(cond.backgrounds)),
            spacing_m=float(rng.uniform(1.3, 2.6)),
            lateral_jitter_m=float(rng.uniform(0.0, 0.4)),
            currents=CurrentSettings(
                velocity=tuple(float(v) for v in rng.normal(0, 0.05, 3) * (1, 1, 0.1)), sigma=(0.03, 0.03, 0.005)
            ),
        )
        robots = []
        for i in range(n):
            body = BodySettings(appearance=str(rng.choice(cond.appearances)), scale=float(rng.uniform(0.9, 1.1)))
            robots.append(
                RobotConfig(id=f"aqua-{i}", rank=i, role="leader" if i == 0 else "follower", body=body, camera=camera)
            )
        world = World(sim, [RobotSpec.of(r) for r in robots], seed=sim.seed)
        cores = [build_core(robots[0], mission=sim.mission, seed=sim.seed)]
        cores += [
            build_core(r, detector=OracleDetector(int(rng.integers(0, 2**31)), miss_rate=0.15, noise=0.05))
            for r in robots[1:]
        ]
        run = Lockstep(world, cores)
        for k in range(int(seconds_per_sequence / run.period)):
            for frame in run.step():
                if k % every == 0 and stats["images"] < count:
                    boxes = _labels(frame.view, cond, (camera.width, camera.height))
                    stem = f"c{seq:04d}_{frame.robot}_{k:05d}"
                    (out / "images" / f"{stem}.jpg").write_bytes(frame.view.jpeg)
                    (out / "labels" / f"{stem}.txt").write_text(format_label(boxes))
                    stats["images"] += 1
                    for key, val in (("boxes", str(len(boxes))), ("water", sim.water), ("background", sim.background)):
                        stats[key][val] = stats[key].get(val, 0) + 1
                    if progress is not None:
                        progress(stats["images"], count)
        seq += 1
    manifest = {
        "kind": "convoy",
        "version": VERSION,
        "seed": seed,
        "count": count,
        "conditions": conditions,
        "conditions_table": dataclasses.asdict(cond),
        "sequences": seq,
        **stats,
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return manifest
