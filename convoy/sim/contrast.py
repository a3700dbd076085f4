"""How much a robot stands out from the water at a range: the physics limit of following by sight.

:func:`contrast_at_range` renders a robot seen from straight behind, at a given range, depth and
water, once with the robot and once without, through the renderer's own image formation
(attenuation, backscatter, forward scatter, the camera's gain and white balance; no sensor noise,
marine snow, motion blur or JPEG, so the figure is the scene's and not one frame's luck). The
contrast is Weber's, ``|I_robot − I_water| / I_water`` over the robot's pixels in linear units,
in the channel where it is largest: what any detector has to work with. Where it is below the
camera's noise a robot cannot be told from the water, whatever the detector.

:func:`empty_views` renders the same water with no robot in it, with every effect of the camera
(noise, marine snow, JPEG): what a detector that fires on them would mistake for a robot.
"""

from __future__ import annotations

import numpy as np

from convoy.sim.geometry import CameraPose, Pose
from convoy.sim.renderer import Renderer, Target
from convoy.sim.settings import BodySettings, CameraSettings, EffectSettings
from convoy.sim.water import Water

_EFFECTS = EffectSettings(noise=False, jpeg=False, marine_snow=0.0, motion_blur=False, caustics=False)


def contrast_at_range(
    water: Water,
    appearance: str,
    range_m: float,
    *,
    depth_m: float = 7.0,
    background: str = "open",
    floor_depth_m: float = 14.0,
    camera: CameraSettings | None = None,
) -> float:
    """Weber contrast (best channel) of a robot of ``appearance`` seen from behind at ``range_m``."""
    if not range_m > 0:
        raise ValueError(f"range_m must be > 0, got {range_m}")
    r, cam = _level(water, depth_m, background, floor_depth_m, camera or CameraSettings(), _EFFECTS, 0)
    target = Target("ahead", Pose(x=range_m, z=-depth_m, yaw=0.0), BodySettings(appearance=appearance))
    rng = np.random.default_rng(0)
    with_robot = r.render(cam, [target], 0.2, rng)
    mask = with_robot.labels > 0
    if not mask.any():
        return 0.0
    without = r.render(cam, [], 0.2, rng)
    lin_r = (with_robot.image[mask].astype(np.float64) / 255.0) ** 2  # the camera's gamma is 2
    lin_w = (without.image[mask].astype(np.float64) / 255.0) ** 2
    water_level = np.maximum(lin_w.mean(axis=0), 1e-6)
    return float(np.max(np.sqrt(np.mean((lin_r - lin_w) ** 2, axis=0)) / water_level))


def empty_views(
    water: Water,
    n: int,
    *,
    depth_m: float = 7.0,
    background: str = "open",
    floor_depth_m: float = 14.0,
    camera: CameraSettings | None = None,
    seed: int = 0,
) -> list[np.ndarray]:
    """``n`` robot-free frames (BGR) of ``water`` from a level camera at ``depth_m``, a camera
    period apart, with the renderer's default effects."""
    if n < 1:
        raise ValueError(f"n must be ≥ 1, got {n}")
    cam_s = camera or CameraSettings()
    r, cam = _level(water, depth_m, background, floor_depth_m, cam_s, EffectSettings(), seed)
    rng = np.random.default_rng(seed)
    return [r.render(cam, [], k / cam_s.rate_hz, rng).image for k in range(n)]


def _level(
    water: Water, depth_m: float, background: str, floor_depth_m: float, camera: CameraSettings, effects, seed: int
) -> tuple[Renderer, CameraPose]:
    """A renderer of ``water`` and a level camera at ``depth_m`` looking along +x."""
    r = Renderer(camera, water, background=background, effects=effects, floor_depth=floor_depth_m, seed=seed)
    return r, CameraPose.looking([0.0, 0.0, -depth_m], yaw=0.0, pitch=0.0)
