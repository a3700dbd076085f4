"""``convoy render``: write the frames one robot's camera sees in a topology's world, and a contact sheet.

The leader swims the topology's mission; the other robots follow with their own agent cores steered
by the oracle detector (the true box with noise), in the lockstep harness at the camera rate.
``--water-sheet FILE`` instead writes one contact sheet across Jerlov water types and backgrounds.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from convoy.agent.lockstep import Lockstep
from convoy.config import load_topology
from convoy.settings import ConfigError
from convoy.sim.geometry import CameraPose, Pose
from convoy.sim.renderer import Renderer, Target
from convoy.sim.settings import BodySettings, CameraSettings
from convoy.sim.water import Water


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--topology", required=True, help="topology TOML with a [simulation] section")
    p.add_argument("--robot", default="", help="whose camera (default: the robot ranked 1, else 0)")
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds (default 10)")
    p.add_argument("--out", default="runs/render", help="output folder (default runs/render)")
    p.add_argument("--boxes", action="store_true", help="draw the ground-truth boxes on the contact sheet")
    p.add_argument("--sheet-frames", type=int, default=12, help="frames on the contact sheet (default 12)")
    p.add_argument("--water-sheet", default="", help="write a contact sheet across water types to this PNG and exit")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a topology value")


def _label(img, text: str):
    import cv2

    cv2.putText(img, text, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def _draw_truth(img, truth):
    import cv2

    h, w = img.shape[:2]
    for rid, t in truth.items():
        x0, y0, x1, y1 = t.box.xyxy()
        cv2.rectangle(img, (int(x0 * w), int(y0 * h)), (int(x1 * w), int(y1 * h)), (0, 255, 255), 1)
        cv2.putText(
            img,
            f"{rid} {t.range_m:.1f}m {t.visible_fraction:.0%}",
            (int(x0 * w), max(10, int(y0 * h) - 3)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35,
            (0, 255, 255),
            1,
            cv2.LINE_AA,
        )
    return img


def simulate(topology, robot_id: str, seconds: float):
    """Yield (time, View) for the robot's camera at the convoy's frame rate while the convoy swims."""
    run = Lockstep.from_topology(topology, detector="oracle")
    leader = run.cores[0].config.id == robot_id
    while run.time < seconds - 1e-9:
        t = run.time
        views = {f.robot: f.view for f in run.step()}
        yield t, run.world.render(robot_id) if leader else views[robot_id]


def contact_sheet(images, columns: int = 4):
    """Tile equally sized images into one image, row by row (blank cells black)."""

    h, w = images[0].shape[:2]
    rows = (len(images) + columns - 1) // columns
    sheet = np.zeros((rows * h, columns * w, 3), np.uint8)
    for k, img in enumerate(images):
        r, c = divmod(k, columns)
        sheet[r * h : (r + 1) * h, c * w : (c + 1) * w] = img
    return sheet


def water_sheet(path: Path, seed: int = 3) -> None:
    """One row per water type, columns: seafloor, reef, open and surface scenes with robots ahead."""
    import cv2

    cam_s = CameraSettings()
    scenes = [
        ("seafloor", 6.0, 9.0, -0.25, [("aqua-yellow", 1.8, 0.1, -6.4, 0.3)]),
        ("reef", 6.0, 8.5, -0.35, [("aqua-red", 1.7, -0.2, -6.5, -0.6), ("aqua-grey", 3.6, 0.8, -6.8, 0.9)]),
        ("open", 8.0, 40.0, 0.0, [("aqua-sensor-pack", 2.0, 0.0, -8.0, 0.0)]),
        ("surface", 2.5, 30.0, 0.35, [("aqua-yellow", 2.0, 0.0, -2.0, 1.2)]),
    ]
    rows = []
    for wt in ("I", "IB", "II", "1C", "3C", "7C"):
        row = []
        for k, (bg, depth, floor, pitch, robots) in enumerate(scenes):
            r = Renderer(cam_s, Water.of_type(wt), background=bg, floor_depth=floor, seed=seed + k)
            cam = CameraPose.looking([0.0, 0.0, -depth], yaw=0.0, pitch=pitch)
            targets = [
                Target(f"r{i}", Pose(x=x, y=y, z=z, yaw=yaw), BodySettings(appearance=a))
                for i, (a, x, y, z, yaw) in enumerate(robots)
            ]
            shot = r.render(cam, targets, 0.37 + 0.1 * k, np.random.default_rng(seed))
            row.append(_label(shot.image.copy(), f"{wt} {bg} {depth:.0f} m"))
        rows.append(np.hstack(row))
    sheet = np.vstack(rows)
    sheet = cv2.resize(sheet, (sheet.shape[1] * 11 // 20, sheet.shape[0] * 11 // 20), interpolation=cv2.INTER_AREA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])


def run(args: argparse.Namespace) -> int:
    import cv2

    if args.water_sheet:
        water_sheet(Path(args.water_sheet))
        print(args.water_sheet)
        return 0
    topo = load_topology(args.topology, args.set)
    if topo.simulation is None:
        raise ConfigError(f"{args.topology}: has no [simulation] section; convoy render needs one")
    if not args.seconds > 0:
        raise ConfigError(f"--seconds must be > 0, got {args.seconds}")
    robot_id = args.robot or (topo.robots[1].id if len(topo.robots) > 1 else topo.robots[0].id)
    topo.robot(robot_id)  # a ConfigError naming the robots if it is not there
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    frames = []
    for k, (t, view) in enumerate(simulate(topo, robot_id, args.seconds)):
        cv2.imwrite(str(out / f"{robot_id}-{k:05d}.png"), view.image)
        frames.append((t, view))
    n = max(1, min(args.sheet_frames, len(frames)))
    picks = [frames[round(i * (len(frames) - 1) / max(n - 1, 1))] for i in range(n)]
    tiles = []
    for t, view in picks:
        img = view.image.copy()
        if args.boxes:
            _draw_truth(img, view.truth)
        tiles.append(_label(img, f"{robot_id} t={t:.1f}s"))
    sheet_path = out / "contact-sheet.png"
    cv2.imwrite(str(sheet_path), contact_sheet(tiles))
    print(f"{len(frames)} frames and {sheet_path}")
    return 0
