"""Draws docs/labelling.jpg: what a ground-truth box covers, and when a robot is labelled at all.

    python docs/labelling.py [OUT]      # default docs/labelling.jpg

Row 1: the four appearances from behind and a little above, mid-stroke. Row 2: one robot seen from
the side, from below, rolled, and half out of the image. Row 3: the visibility rule in water 7C, a
bright and a dark robot at three ranges around the water's contrast-1 visibility range: a box
(green) where the robot's own contrast reaches the 2% floor, a note where it does not (no label).
Every box is the renderer's truth: the projection of the whole body, shell and flippers, clipped
to the image.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import numpy as np

from convoy.sim.geometry import CameraPose, Pose
from convoy.sim.renderer import Renderer, Target
from convoy.sim.settings import BodySettings, CameraSettings
from convoy.sim.water import Water

CAM = CameraSettings()
APPEARANCES = ("aqua-yellow", "aqua-red", "aqua-grey", "aqua-sensor-pack")


def panel(water: str, target: Target, cam: CameraPose, caption: str, t: float = 0.3) -> np.ndarray:
    r = Renderer(CAM, Water.of_type(water), background="open", floor_depth=14.0, seed=1)
    shot = r.render(cam, [target], t, np.random.default_rng(1))
    img = shot.image.copy()
    truth = shot.truth.get(target.id)
    if truth is not None:
        x0, y0, x1, y1 = (round(v * s) for v, s in zip(truth.box.xyxy(), (CAM.width, CAM.height) * 2, strict=True))
        cv2.rectangle(img, (x0, y0), (min(x1, CAM.width - 1), min(y1, CAM.height - 1)), (60, 230, 60), 1)
        finite = math.isfinite(truth.contrast)
        note = f"{water}  {truth.range_m:.1f} m  contrast {truth.contrast:.3f}" if finite else water
    else:
        note = f"{water}: no label (contrast below 0.02)"
    for text, y in ((caption, 16), (note, CAM.height - 8)):
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.42, 1)
        cv2.rectangle(img, (3, y - th - 3), (9 + tw, y + 4), (0, 0, 0), -1)
        cv2.putText(img, text, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def main(out: Path) -> None:
    behind = CameraPose.looking([0.0, 0.0, -6.8], yaw=0.0, pitch=-0.15)
    row1 = [
        panel("IB", Target("a", Pose(x=1.6, z=-7.0, yaw=0.35), BodySettings(appearance=a)), behind, a)
        for a in APPEARANCES
    ]
    level = CameraPose.looking([0.0, 0.0, -7.0], yaw=0.0)
    below = CameraPose.looking([0.0, 0.0, -8.2], yaw=0.0, pitch=0.6)
    pack = BodySettings(appearance="aqua-sensor-pack")
    row2 = [
        panel("IB", Target("a", Pose(x=1.8, z=-7.0, yaw=math.pi / 2), pack), level, "side"),
        panel("IB", Target("a", Pose(x=1.5, z=-7.0, yaw=0.2), pack), below, "from below"),
        panel("IB", Target("a", Pose(x=1.6, z=-7.0, roll=0.6, yaw=0.3), pack), level, "rolled"),
        panel("IB", Target("a", Pose(x=1.4, y=0.75, z=-7.0), pack), level, "half out: box clipped"),
    ]
    vis = Water.of_type("7C").visibility_m()
    row3 = [
        panel("7C", Target("a", Pose(x=r, z=-7.0), BodySettings(appearance=a)), level, f"{a} at {r:.1f} m")
        for a, r in (
            ("aqua-red", vis - 0.6),
            ("aqua-red", vis + 0.5),
            ("aqua-grey", vis - 0.6),
            ("aqua-grey", vis + 0.5),
        )
    ]
    sheet = np.vstack([np.hstack(row) for row in (row1, row2, row3)])
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), sheet, [cv2.IMWRITE_JPEG_QUALITY, 90])
    print(f"wrote {out} ({sheet.shape[1]}x{sheet.shape[0]}); 7C visibility for a contrast-1 object {vis:.2f} m")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("labelling.jpg"))
