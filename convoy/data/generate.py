"""Synthetic datasets from the simulator's renderer, reproducible from a seed (DESIGN §7).

Three kinds, after the paper's data (§III):

- ``third-person``: a diver's-eye view (hand-held camera of varied field of view) with the robot
  near the centre of the image at 0.8–8 m (log-uniform, so mostly near; ``Conditions.range_m``,
  ``--range-m``), any heading; ~10% robot-free frames.
- ``overlay``: the robot rendered alone (:meth:`Renderer.foreground`) and pasted over a robot-free
  view at a random scale (range 0.6–8 m) and place anywhere in the image, the paper's 48,000-image
  augmentation (range 0.5–12 m, log-uniform); ~10% robot-free frames.
- ``first-person``: sequences from a follower's front camera, the leader moving relative to it
  along scripted, smoothly varying motion (range, bearing, elevation and heading follow
  Ornstein–Uhlenbeck processes toward targets that switch every 1–4 s), including spells where the
  leader swings out of the field of view or falls back beyond the visibility range (at most 12 m;
  in clearer water it stays visible, small), so that ≥ 20% of frames
  have no visible robot. Written as a YOLO directory (stems ``<sequence>_<frame>``) and in the
  MOTChallenge layout under ``mot/``.

Each kind draws its conditions (water type and turbidity, background, depths, appearance) from a
:class:`Conditions` table: ``TRAIN`` for the training kinds and ``TEST`` for first-person by
default, which uses water types training never sees, deeper (darker) water and only the
sensor-pack appearance (one of four appearances in training). Labels come from the renderer's ground truth: a robot counts as visible when
at least ``min_visible_fraction`` of its silhouette is in the image and its box is at least
``min_box_px`` pixels on each side; otherwise the label file is empty, or, in first-person sets,
holds the robot's box as *don't care* (class 1, :func:`dont_care_box`): a robot leaving the image at
its edge, or one too small, that the metrics neither reward nor penalise a detector for.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

import convoy.sim
from convoy.data import mot
from convoy.data.yolo import DONT_CARE, format_label
from convoy.files import write_atomic
from convoy.sim.geometry import CameraPose, Pose, rotation
from convoy.sim.renderer import Renderer, Target, decode_jpeg, encode_jpeg
from convoy.sim.settings import BodySettings, CameraSettings, EffectSettings
from convoy.sim.water import Water
from convoy.types import Box

GENERATOR_VERSION = 2
"""2: first-person label files mark robots under the visible cut-off as don't care (class 1)."""
KINDS = ("third-person", "overlay", "first-person")


HEADINGS = ("any", "behind")
"""The third-person robot's headings (:attr:`Conditions.heading`)."""


@dataclass(frozen=True)
class Conditions:
    """The ranges a dataset's scenes are drawn from."""

    water_types: tuple[str, ...]
    backgrounds: tuple[str, ...]
    appearances: tuple[str, ...]
    camera_depth_m: tuple[float, float]
    floor_depth_m: tuple[float, float]
    hfov_deg: tuple[float, float]
    marine_snow: tuple[float, float]
    negatives: float = 0.1
    """Third-person and overlay: the share of frames rendered with no robot (0–1): the camera's own
    random view of the scene's water and background, as a detector that must stay silent sees it."""
    min_visible_fraction: float = 0.2
    min_box_px: float = 3.0
    water_continuum: bool = False
    """Draw water from the continuum along the Jerlov series (:meth:`Water.continuum`), avoiding
    ``water_types``' neighbourhoods, instead of drawing one of ``water_types``."""
    range_m: tuple[float, float] = (0.8, 8.0)
    """The third-person robot's range from the camera, m (log-uniform, capped by the water's
    visibility); ``(0.6, 1.2)`` gives close views, robots up to the image's width. Closer, the
    robot can fill the image with under ``min_visible_fraction`` of it in view, and such a frame
    is labelled robot-free."""

    heading: str = "any"
    """The third-person robot's heading: ``"any"``, or ``"behind"``: facing away from the camera
    within ±0.5 rad, as a follower sees the robot ahead."""

    def __post_init__(self) -> None:
        if self.heading not in HEADINGS:
            raise ValueError(f"heading must be one of {', '.join(HEADINGS)}, got {self.heading!r}")
        lo, hi = self.range_m
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise ValueError(f"range_m must be two ranges 0 < MIN ≤ MAX (m), got {self.range_m}")
        if not 0.0 <= self.negatives <= 1.0:
            raise ValueError(f"negatives must be a share 0 ≤ SHARE ≤ 1, got {self.negatives}")
        for name in ("camera_depth_m", "floor_depth_m", "marine_snow"):
            lo, hi = getattr(self, name)
            if not (0 <= lo <= hi and math.isfinite(hi)):
                raise ValueError(f"{name} must be two values 0 ≤ MIN ≤ MAX, got {getattr(self, name)}")


TRAIN = Conditions(
    water_types=("I", "IB", "II", "1C", "3C", "7C"),
    backgrounds=("seafloor", "reef", "open", "surface"),
    appearances=("aqua-yellow", "aqua-red", "aqua-grey", "aqua-sensor-pack"),
    camera_depth_m=(1.5, 14.0),
    floor_depth_m=(6.0, 20.0),
    hfov_deg=(60.0, 90.0),
    marine_snow=(0.0, 2.0),
)
"""Training conditions: the third-person and overlay sets.

The sensor pack is one appearance in four: a detector that never saw it boxes the hull alone and
loses a third of its IoU on a robot wearing it (measured: 0.44 vs 0.6), as a real deployment would
if it trained on footage of the bare robot.
"""

TEST = Conditions(
    water_types=("IA", "III", "5C"),
    backgrounds=("seafloor", "reef", "open"),
    appearances=("aqua-sensor-pack",),
    camera_depth_m=(8.0, 16.0),
    floor_depth_m=(12.0, 22.0),
    hfov_deg=(74.0, 74.0),
    marine_snow=(0.5, 3.0),
)
"""Test conditions (first-person): water types, depths (light) and an appearance training never sees."""

TRAIN_WIDE = replace(TRAIN, water_types=TEST.water_types, water_continuum=True)
"""The training conditions with water from the continuum between and beyond the Jerlov types
(turbid coastal water past 9C included), kept away from the test table's water types."""

CONDITIONS = {"train": TRAIN, "test": TEST, "train-wide": TRAIN_WIDE}


@dataclass
class _Scene:
    renderer: Any
    water: str
    background: str
    depth: float
    appearance: str


def _scene(cond: Conditions, rng: np.random.Generator, seed: int, camera: Any | None = None) -> _Scene:

    water = (
        Water.continuum(rng, avoid=cond.water_types) if cond.water_continuum else Water.random(rng, cond.water_types)
    )
    background = str(rng.choice(cond.backgrounds))
    floor = float(rng.uniform(*cond.floor_depth_m))
    depth = float(min(rng.uniform(*cond.camera_depth_m), floor - 1.0))
    cam = camera or CameraSettings(hfov_deg=float(rng.uniform(*cond.hfov_deg)))
    effects = EffectSettings(marine_snow=float(rng.uniform(*cond.marine_snow)))
    r = Renderer(cam, water, background=background, effects=effects, floor_depth=floor, seed=seed)
    return _Scene(r, water.name, background, max(depth, 0.5), str(rng.choice(cond.appearances)))


def _direction(az: float, el: float) -> np.ndarray:
    """Unit vector in a body frame (x forward, y left, z up) at azimuth ``az`` (left +) and elevation ``el``."""
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def visible_box(truth: Any, cond: Conditions, size: tuple[int, int]) -> Box | None:
    """The label box of one robot's ground truth, or None when it does not count as visible (see above)."""
    if truth is None or truth.visible_fraction < cond.min_visible_fraction:
        return None
    if truth.box.w * size[0] < cond.min_box_px or truth.box.h * size[1] < cond.min_box_px:
        return None
    return truth.box


def dont_care_box(truth: Any, counted: Box | None) -> Box | None:
    """The box of a robot the renderer shows in the image (a part of it in view, its contrast enough)
    that :func:`visible_box` did not count (``counted`` is None): too little of it in the image, or too small."""
    if counted is not None or truth is None or truth.visible_fraction <= 0 or truth.box.area <= 0:
        return None
    return truth.box


def _target(scene: _Scene, pos: np.ndarray, yaw: float, pitch: float, roll: float, rng: np.random.Generator) -> Any:

    body = BodySettings(appearance=scene.appearance, gait_hz=float(rng.uniform(1.5, 3.0)))
    pose = Pose(x=float(pos[0]), y=float(pos[1]), z=float(pos[2]), roll=roll, pitch=pitch, yaw=yaw)
    return Target("robot", pose, body, gait_phase=float(rng.uniform(0, 2 * math.pi)))


def _view(scene: _Scene, rng: np.random.Generator) -> tuple[Any, float, float]:

    yaw = float(rng.uniform(-math.pi, math.pi))
    pitch = float(rng.uniform(-0.35, 0.25))
    cam = CameraPose.looking([0.0, 0.0, -scene.depth], yaw=yaw, pitch=pitch, roll=float(rng.normal(0, 0.05)))
    return cam, yaw, pitch


def _third_person(
    scene: _Scene, cond: Conditions, rng: np.random.Generator, negative: bool, overlay: bool
) -> tuple[np.ndarray, Box | None]:

    r = scene.renderer
    cam, yaw, pitch = _view(scene, rng)
    t = float(rng.uniform(0, 20))
    hfov = math.radians(r.camera.hfov_deg)
    vfov = 2 * math.atan(math.tan(hfov / 2) * r.camera.height / r.camera.width)
    reach = max(1.0, 0.8 * r.visibility_m)
    if overlay:
        rng_m = float(np.exp(rng.uniform(math.log(0.5), math.log(max(0.6, min(12.0, reach))))))
        az, el = float(rng.uniform(-0.55, 0.55) * hfov), float(rng.uniform(-0.55, 0.55) * vfov)
    else:
        lo, hi = cond.range_m
        rng_m = float(np.exp(rng.uniform(math.log(lo), math.log(max(1.125 * lo, min(hi, reach))))))
        az, el = float(rng.normal(0, 0.1) * hfov), float(rng.normal(0, 0.1) * vfov)
    targets = []
    if not negative:
        pos = cam.position + rotation(0.0, 0.0, yaw) @ (rotation(0.0, pitch, 0.0) @ _direction(az, el)) * rng_m
        heading = float(rng.uniform(-math.pi, math.pi))
        if cond.heading == "behind":  # the same draw, so the default sets stay as they were
            heading = yaw + 0.5 * heading / math.pi
        targets = [_target(scene, pos, heading, float(rng.normal(0, 0.2)), float(rng.normal(0, 0.2)), rng)]
    if overlay:
        bg_cam, _, _ = _view(scene, rng)
        background = r.render(bg_cam, [], t, rng).image
        if not targets:
            return background, None
        fg = r.foreground(cam, targets, t, rng)
        image = r.composite(background, fg, rng)
        image = decode_jpeg(encode_jpeg(image, r.camera.jpeg_quality))
        return image, visible_box(fg.truth.get("robot"), cond, (r.camera.width, r.camera.height))
    shot = r.render(cam, targets, t, rng)
    return shot.image, visible_box(shot.truth.get("robot"), cond, (r.camera.width, r.camera.height))


class _OU:
    """An Ornstein–Uhlenbeck process pulled toward a target that the caller moves."""

    def __init__(self, x: float, tau: float, sigma: float) -> None:
        self.x, self.tau, self.sigma, self.target = x, tau, sigma, x

    def step(self, dt: float, rng: np.random.Generator) -> float:
        self.x += (self.target - self.x) * dt / self.tau + self.sigma * math.sqrt(dt) * float(rng.normal())
        return self.x


def _first_person_sequence(scene: _Scene, cond: Conditions, rng: np.random.Generator, frames: int, fps: float):
    """Yield (image, box or None, visible fraction, don't-care box or None) for one follower-camera sequence."""

    r = scene.renderer
    hfov = math.radians(r.camera.hfov_deg)
    vis = r.visibility_m
    dt = 1.0 / fps
    rng_p = _OU(float(rng.uniform(1.2, min(3.5, 0.6 * vis + 0.8))), 1.5, 0.15)
    az = _OU(float(rng.normal(0, 0.1)), 0.8, 0.05)
    el = _OU(float(rng.normal(0, 0.05)), 0.8, 0.04)
    ryaw = _OU(float(rng.normal(0, 0.3)), 1.2, 0.15)
    heading = float(rng.uniform(-math.pi, math.pi))
    depth = scene.depth
    t0 = float(rng.uniform(0, 100))
    switch_at = 0.0
    prev_az = az.x
    for k in range(frames):
        t = k * dt
        if t >= switch_at:
            switch_at = t + float(rng.uniform(1.0, 4.0))
            u = rng.random()
            if u < 0.25:  # the leader swings out of view to one side
                az.target = float(rng.choice([-1, 1])) * float(rng.uniform(0.6, 1.0)) * hfov
            elif u < 0.35:  # or falls back beyond the visibility
                rng_p.target = min(float(rng.uniform(1.1, 1.5)) * vis + 1.0, 12.0)
            else:
                az.target = float(rng.normal(0, 0.12)) * hfov
                el.target = float(rng.normal(0, 0.08))
                rng_p.target = float(np.clip(rng.normal(2.2, 0.8), 0.9, max(1.2, 0.7 * vis)))
                ryaw.target = float(rng.normal(0, 0.35))
        for p in (rng_p, az, el, ryaw):
            p.step(dt, rng)
        rng_p.x = max(rng_p.x, 0.7)
        heading += 0.15 * dt * math.sin(0.3 * t)
        wob = math.radians(1.0) * math.sin(2 * math.pi * 2.5 * (t0 + t))
        omega = (0.0, 0.0, -(az.x - prev_az) / dt)
        prev_az = az.x
        cam = CameraPose.looking([0.0, 0.0, -depth], yaw=heading, pitch=wob, roll=0.5 * wob)
        cam = CameraPose(cam.position, cam.rotation, omega, 0.6)
        pos = cam.position + rotation(0.0, 0.0, heading) @ _direction(az.x, el.x) * rng_p.x
        tgt = _target(scene, pos, heading + az.x + ryaw.x, float(rng.normal(0, 0.03)), float(rng.normal(0, 0.03)), rng)
        shot = r.render(cam, [tgt], t0 + t, rng)
        truth = shot.truth.get("robot")
        box = visible_box(truth, cond, (r.camera.width, r.camera.height))
        seen = truth.visible_fraction if truth is not None and box is not None else 0.0
        yield shot.image, box, seen, dont_care_box(truth, box)


def generate(
    kind: str,
    count: int,
    seed: int,
    out: Path,
    conditions: Conditions | None = None,
    *,
    sequence_length: int = 150,
    scene_size: int = 25,
    command: str = "",
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Write ``count`` labelled images of ``kind`` under ``out`` (YOLO layout + ``manifest.json``); returns the manifest.

    Everything is drawn from ``numpy.random.default_rng([seed, …])``, so the same arguments give the
    same dataset. ``out`` must not already hold a dataset.
    """

    if kind not in KINDS:
        raise ValueError(f"dataset kind must be one of {', '.join(KINDS)}, got {kind!r}")
    if count < 1:
        raise ValueError(f"dataset count must be ≥ 1, got {count}")
    out = Path(out)
    if (out / "manifest.json").exists():
        raise ValueError(f"{out}: already holds a dataset (manifest.json); choose another --out")
    cond = conditions or (TEST if kind == "first-person" else TRAIN)
    images_dir, labels_dir = out / "images", out / "labels"
    images_dir.mkdir(parents=True, exist_ok=True)
    labels_dir.mkdir(parents=True, exist_ok=True)
    kind_id = KINDS.index(kind)
    stats: dict[str, Any] = {
        "images": 0,
        "with_robot": 0,
        "without_robot": 0,
        "dont_care": 0,
        "water": {},
        "background": {},
        "appearance": {},
    }

    def record(
        name: str, image: np.ndarray | bytes, box: Box | None, scene: _Scene, dont_care: Box | None = None
    ) -> bytes:
        data = image if isinstance(image, bytes) else encode_jpeg(image, 90)
        (images_dir / f"{name}.jpg").write_bytes(data)
        label = format_label([box] if box is not None else [])
        label += format_label([dont_care] if dont_care is not None else [], DONT_CARE)
        (labels_dir / f"{name}.txt").write_text(label)
        stats["images"] += 1
        stats["with_robot" if box is not None else "without_robot"] += 1
        stats["dont_care"] += dont_care is not None
        water = scene.water.split("@")[0]  # a continuum water counts under its segment (e.g. 7C~9C)
        for key, val in (("water", water), ("background", scene.background), ("appearance", scene.appearance)):
            stats[key][val] = stats[key].get(val, 0) + 1
        if progress is not None:
            progress(stats["images"], count)
        return data

    sequences: list[str] = []
    scenes: dict[str, dict[str, Any]] = {}
    if kind == "first-person":
        camera = CameraSettings()
        n_seq = math.ceil(count / sequence_length)
        for q in range(n_seq):
            rng = np.random.default_rng([seed, kind_id, q])
            scene = _scene(cond, rng, seed=int(rng.integers(1 << 31)), camera=camera)
            length = min(sequence_length, count - q * sequence_length)
            seq = f"fp{seed}-{q:03d}"
            sequences.append(seq)
            scenes[seq] = {
                "water": scene.water,
                "background": scene.background,
                "appearance": scene.appearance,
                "depth_m": round(scene.depth, 2),
                "visibility_m": round(scene.renderer.visibility_m, 2),
            }
            frames = []
            for k, (image, box, vis, dont_care) in enumerate(
                _first_person_sequence(scene, cond, rng, length, camera.rate_hz)
            ):
                data = record(f"{seq}_{k + 1:05d}", image, box, scene, dont_care)
                frames.append((data, box, vis))
            mot.write_sequence(out / "mot" / seq, frames, (camera.width, camera.height), camera.rate_hz)
    else:
        n_scene = math.ceil(count / scene_size)
        for q in range(n_scene):
            rng = np.random.default_rng([seed, kind_id, q])
            scene = _scene(cond, rng, seed=int(rng.integers(1 << 31)))
            for k in range(min(scene_size, count - q * scene_size)):
                image, box = _third_person(scene, cond, rng, rng.random() < cond.negatives, kind == "overlay")
                record(f"{kind}-{seed}-{q * scene_size + k:06d}", image, box, scene)
    manifest = {
        "generator": "convoy.data.generate",
        "version": GENERATOR_VERSION,
        "renderer_sha256": renderer_digest(),
        "kind": kind,
        "seed": seed,
        "count": count,
        "sequences": kind == "first-person",
        "sequence_names": sequences,
        "sequence_conditions": scenes,
        "sequence_length": sequence_length if kind == "first-person" else 0,
        "conditions": asdict(cond),
        "stats": {**stats, "fraction_without_robot": round(stats["without_robot"] / max(1, stats["images"]), 4)},
        "command": command,
    }
    write_atomic(out / "manifest.json", json.dumps(manifest, indent=1) + "\n")
    return manifest


def renderer_digest() -> str:
    """sha256 over the simulator sources that shape the images (renderer, robot model, water, textures).

    Recorded in every manifest: the same seed reproduces the same dataset only with the same renderer.
    """

    h = hashlib.sha256()
    root = Path(convoy.sim.__file__).parent
    for name in ("renderer.py", "robot_model.py", "water.py", "textures.py", "geometry.py", "settings.py"):
        f = root / name
        if f.is_file():
            h.update(name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def conditions_named(name: str, **overrides: Any) -> Conditions:
    """The conditions table ``name`` (one of :data:`CONDITIONS`), with fields replaced by ``overrides``."""
    if name not in CONDITIONS:
        raise ValueError(f"conditions must be one of {', '.join(CONDITIONS)}, got {name!r}")
    return replace(CONDITIONS[name], **overrides)
