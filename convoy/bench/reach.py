"""How near and how far a detector finds the robot ahead: found share and box width by range.

``convoy bench reach --format json`` → one row per water, appearance and range:
``{"water", "appearance", "range_m", "frames", "found", "width_ratio", "contrast"}``. Each frame is
a level camera at 7 m depth over the reef with a robot straight ahead at ``range_m`` (centre to
camera), jittered by ±0.1 m sideways and in depth, ±0.4 rad in yaw and ±0.2 rad in pitch, its
flippers at a different phase, with every effect of the renderer on (noise, JPEG, marine snow,
blur, caustics). ``found`` is the share of frames whose labelled robot a detection at the
detector's own threshold overlaps with IoU ≥ 0.3; ``width_ratio`` the median of the best-overlapping
detection's width over the true box's width (1.0: the right size; below it the servo thinks the
robot farther than it is); ``contrast`` the robot's median contrast in the frames
(:class:`~convoy.sim.renderer.TargetTruth`). Frames whose robot the ground truth leaves out (out of
sight) are not counted. Deterministic for a seed.
"""

from __future__ import annotations

import argparse
import math
import os

import numpy as np

from convoy.perception.detector import create
from convoy.perception.models.weights import WeightsError
from convoy.perception.settings import DetectorSettings
from convoy.settings import ConfigError
from convoy.sim.geometry import CameraPose, Pose
from convoy.sim.renderer import Renderer, Target, decode_jpeg
from convoy.sim.settings import APPEARANCES, WATER_TYPES, BodySettings, CameraSettings, EffectSettings
from convoy.sim.water import Water

DEPTH_M = 7.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--detector", default="reduced_yolo", help="a registry name (default reduced_yolo)")
    p.add_argument("--weights", default="", help="weights file (default: the detector's shipped ones)")
    p.add_argument("--waters", default="IB,5C,7C,9C", help="comma-separated Jerlov types (default IB,5C,7C,9C)")
    p.add_argument("--appearances", default="aqua-yellow,aqua-red", help="comma-separated robot appearances")
    p.add_argument("--ranges", default="0.5,0.7,0.9,1.2,1.5,2.0,2.5", help="comma-separated ranges, m")
    p.add_argument("--frames", type=int, default=12, help="frames per row (default 12)")
    p.add_argument("--seed", type=int, default=7)


def _names(text: str, allowed, what: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in allowed]
    if not names or bad:
        raise ConfigError(f"--{what} must be one or more of {', '.join(allowed)}, got {text!r}")
    return names


def _ranges(text: str) -> list[float]:
    try:
        out = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ConfigError(f"--ranges must be comma-separated numbers of metres, got {text!r}") from None
    if not out or not all(math.isfinite(r) and r > 0 for r in out):
        raise ConfigError(f"--ranges must be > 0 m, got {text!r}")
    return out


def row(detector, water_type: str, appearance: str, range_m: float, frames: int, seed: int) -> dict:
    """One row of the benchmark: ``frames`` frames of a robot of ``appearance`` at ``range_m``."""
    camera = CameraSettings()
    renderer = Renderer(camera, Water.of_type(water_type), background="reef", effects=EffectSettings(), seed=seed)
    cam = CameraPose.looking([0.0, 0.0, -DEPTH_M], yaw=0.0, pitch=0.0)
    rng = np.random.default_rng([seed, int(range_m * 1000)])
    found, ratios, contrasts, n = 0, [], [], 0
    for k in range(frames):
        u = rng.uniform(-1.0, 1.0, 4)
        pose = Pose(x=range_m, y=0.1 * u[0], z=-DEPTH_M + 0.1 * u[1], yaw=0.4 * u[2], pitch=0.2 * u[3])
        t = k / camera.rate_hz
        shot = renderer.render(cam, [Target("ahead", pose, BodySettings(appearance=appearance), 0.7 * k)], t, rng)
        truth = shot.truth.get("ahead")
        if truth is None:
            continue
        n += 1
        contrasts.append(truth.contrast)
        image = decode_jpeg(shot.jpeg) if shot.jpeg is not None else shot.image
        dets = detector.detect(image, t)
        if not dets:
            continue
        best = max(dets, key=lambda d: d.box.iou(truth.box))
        found += best.box.iou(truth.box) >= 0.3
        ratios.append(best.box.w / truth.box.w)
    return {
        "water": water_type,
        "appearance": appearance,
        "range_m": range_m,
        "frames": n,
        "found": round(found / n, 3) if n else None,
        "width_ratio": round(float(np.median(ratios)), 3) if ratios else None,
        "contrast": round(float(np.median(contrasts)), 3) if contrasts else None,
    }


def run(args: argparse.Namespace) -> list[dict]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    waters = _names(args.waters, WATER_TYPES, "waters")
    appearances = _names(args.appearances, APPEARANCES, "appearances")
    ranges = _ranges(args.ranges)
    if args.frames < 1:
        raise ConfigError(f"--frames must be ≥ 1, got {args.frames}")
    try:
        detector = create(DetectorSettings(name=args.detector, weights=args.weights), ".")
    except WeightsError as exc:
        raise ConfigError(str(exc)) from None
    return [row(detector, w, a, r, args.frames, args.seed) for w in waters for a in appearances for r in ranges]
