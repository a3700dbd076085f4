"""The camera model: projection to the analytic box, attenuation by range, ground truth, determinism."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from convoy.sim.contrast import contrast_at_range
from convoy.sim.geometry import CameraPose, Pose, rotation
from convoy.sim.renderer import SURFACE_CLEARANCE_M, Renderer, Target, decode_jpeg, encode_jpeg, submerged
from convoy.sim.robot_model import model
from convoy.sim.settings import BodySettings, CameraSettings, EffectSettings, SimulationSettings
from convoy.sim.water import Water
from convoy.sim.world import RobotSpec, World

CLEAN = EffectSettings(
    attenuation=True,
    backscatter=False,
    forward_scatter=False,
    marine_snow=0.0,
    caustics=False,
    motion_blur=False,
    noise=False,
    vignetting=0.0,
    jpeg=False,
    white_balance=0.0,
    exposure=0.15,
)
STILL = BodySettings(flipper_amplitude_deg=0.0, gait_wobble_deg=0.0)
CAM = CameraSettings()


def _expected_box(pose: Pose, cam: CameraPose, body: BodySettings) -> tuple[float, float, float, float]:
    """Project the model's points with a pinhole written out here (x right, y down)."""
    pts_b = model(body.appearance, body.scale).extent(0.0, body.gait_hz, body.flipper_amplitude_deg)
    pts_w = pts_b @ rotation(pose.roll, pose.pitch, pose.yaw).T + pose.position
    rel = pts_w - cam.position
    fwd, left, up = cam.rotation[:, 2], -cam.rotation[:, 0], -cam.rotation[:, 1]
    f = CAM.width / 2 / math.tan(math.radians(CAM.hfov_deg) / 2)
    u = (CAM.width - 1) / 2 - f * (rel @ left) / (rel @ fwd) + 0.5
    v = (CAM.height - 1) / 2 - f * (rel @ up) / (rel @ fwd) + 0.5
    return u.min() / CAM.width, v.min() / CAM.height, u.max() / CAM.width, v.max() / CAM.height


@pytest.mark.parametrize(
    ("pose", "cam_pitch"),
    [
        (Pose(x=2.0, z=-5.0), 0.0),
        (Pose(x=3.0, y=0.4, z=-5.2, yaw=math.pi / 2), 0.0),
        (Pose(x=1.6, y=-0.3, z=-5.6, yaw=0.7, pitch=0.2, roll=-0.1), -0.2),
    ],
)
def test_a_robot_at_a_known_pose_projects_to_the_analytic_box(pose: Pose, cam_pitch: float) -> None:
    r = Renderer(CAM, Water.of_type("IB"), background="open", effects=CLEAN)
    cam = CameraPose.looking([0.0, 0.0, -5.0], yaw=0.0, pitch=cam_pitch)
    shot = r.render(cam, [Target("a", pose, STILL)], 0.0, np.random.default_rng(0))
    got = shot.truth["a"].box.xyxy()
    assert got == pytest.approx(_expected_box(pose, cam, STILL), abs=1e-6)
    # and the raster agrees with the geometry to a pixel
    ys, xs = np.nonzero(shot.labels == 1)
    raster = (xs.min() / CAM.width, ys.min() / CAM.height, (xs.max() + 1) / CAM.width, (ys.max() + 1) / CAM.height)
    assert raster == pytest.approx(got, abs=1.5 / CAM.height)
    assert shot.truth["a"].range_m == pytest.approx(float(np.linalg.norm(pose.position - cam.position)))


def test_box_width_matches_the_pinhole_formula() -> None:
    r = Renderer(CAM, Water.of_type("IB"), background="open", effects=CLEAN)
    d = 6.0
    shot = r.render(
        CameraPose.looking([0, 0, -5], 0.0), [Target("a", Pose(x=d, z=-5.0), STILL)], 0.0, np.random.default_rng(0)
    )
    half_width = float(np.abs(model("aqua-yellow", 1.0).extent(0.0, 2.5, 0.0)[:, 1]).max())
    nearest = d + float(model("aqua-yellow", 1.0).extent(0.0, 2.5, 0.0)[:, 0].min())
    assert shot.truth["a"].box.w * CAM.width == pytest.approx(2 * CAM.focal_px * half_width / nearest, rel=0.01)
    assert shot.truth["a"].box.cx == pytest.approx(0.5, abs=1e-3)


def test_truth_is_clipped_partial_and_absent_out_of_view() -> None:
    r = Renderer(CAM, Water.of_type("IB"), background="open", effects=CLEAN)
    cam = CameraPose.looking([0, 0, -5], 0.0)
    f = CAM.focal_px
    edge_y = 2.0 * (CAM.width / 2) / f  # the robot's centre on the image's left edge
    shot = r.render(cam, [Target("a", Pose(x=2.0, y=edge_y, z=-5.0), STILL)], 0.0, np.random.default_rng(0))
    t = shot.truth["a"]
    assert t.box.xyxy()[0] == 0.0 and 0.3 < t.visible_fraction < 0.7
    behind = r.render(cam, [Target("a", Pose(x=-2.0, z=-5.0), STILL)], 0.0, np.random.default_rng(0))
    aside = r.render(cam, [Target("a", Pose(x=0.5, y=3.0, z=-5.0), STILL)], 0.0, np.random.default_rng(0))
    assert behind.truth == {} and aside.truth == {}


def _shot(water: Water, appearance: str, range_m: float, floor: float = 0.02):
    r = Renderer(CAM, water, background="open", floor_depth=14.0, visibility_contrast=floor)
    cam = CameraPose.looking([0, 0, -7], 0.0)
    target = Target("a", Pose(x=range_m, z=-7.0), BodySettings(appearance=appearance))
    return r.render(cam, [target], 0.2, np.random.default_rng(0)).truth.get("a")


@pytest.mark.parametrize(
    ("water", "appearance", "range_m"),
    [
        ("III", "aqua-sensor-pack", 2.0),
        ("5C", "aqua-grey", 3.0),
        ("7C", "aqua-red", 2.0),
        ("9C", "aqua-sensor-pack", 1.9),
    ],
)
def test_the_truths_contrast_is_the_robots_own_against_the_water(water: str, appearance: str, range_m: float) -> None:
    """The truth's contrast (the scene's, before forward scatter and the camera) is within 25% of the
    contrast measured on rendered images with and without the robot."""
    truth = _shot(Water.of_type(water), appearance, range_m)
    assert truth is not None
    assert truth.contrast == pytest.approx(contrast_at_range(Water.of_type(water), appearance, range_m), rel=0.25)


def test_a_robot_is_in_the_truth_while_its_own_contrast_is_above_the_floor() -> None:
    water = Water.of_type("7C")
    vis = water.visibility_m()  # where a contrast-1 object fades to 2%
    bright = _shot(water, "aqua-red", vis + 0.5)  # a bright robot stands out beyond it
    assert bright is not None and bright.contrast >= 0.02 and bright.range_m > vis
    assert _shot(water, "aqua-grey", vis + 0.9) is None  # a dark one has faded
    # with a 4% floor the grey robot fades inside that floor's contrast-1 range, the near one does not
    inside = water.visibility_m(0.04) - 0.2
    assert _shot(water, "aqua-grey", inside, floor=0.04) is None
    near = _shot(water, "aqua-grey", 1.0, floor=0.04)
    assert near is not None and near.contrast >= 0.04


def test_without_backscatter_the_visibility_range_stands_in() -> None:
    water = Water.of_type("7C")
    r = Renderer(CAM, water, background="open", effects=CLEAN)
    cam = CameraPose.looking([0, 0, -5], 0.0)
    near = r.render(cam, [Target("a", Pose(x=1.5, z=-5.0))], 0.0, np.random.default_rng(0))
    far = r.render(cam, [Target("a", Pose(x=water.visibility_m() + 0.5, z=-5.0))], 0.0, np.random.default_rng(0))
    assert near.truth["a"].contrast == math.inf and far.truth == {}


def test_occlusion_by_a_nearer_robot_lowers_the_visible_fraction() -> None:
    r = Renderer(CAM, Water.of_type("IB"), background="open", effects=CLEAN)
    cam = CameraPose.looking([0, 0, -5], 0.0)
    shot = r.render(
        cam,
        [Target("far", Pose(x=4.0, z=-5.0), STILL), Target("near", Pose(x=1.5, z=-5.0), STILL)],
        0.0,
        np.random.default_rng(0),
    )
    assert shot.truth["near"].visible_fraction > 0.95
    assert "far" not in shot.truth or shot.truth["far"].visible_fraction < 0.2


@pytest.mark.parametrize(("water_type", "exposure"), [("I", 0.2), ("II", 0.9), ("3C", 1.0)])
def test_attenuation_per_channel_falls_with_range_as_the_formula_says(water_type: str, exposure: float) -> None:
    """Linear radiance of the robot's top seen from two heights differs by e^(−β^D_c Δz) per channel."""
    water = Water.of_type(water_type)
    r = Renderer(CAM, water, background="open", effects=dataclasses.replace(CLEAN, exposure=exposure))
    pose = Pose(x=0.0, z=-6.0)
    means = []
    for height in (1.0, 2.5):
        cam = CameraPose.looking([0.0, 0.0, -6.0 + 0.065 + height], yaw=0.0, pitch=-math.pi / 2)
        gain = r._gain(cam.depth)  # auto-exposure follows the camera's depth; undo it
        grey = dataclasses.replace(STILL, appearance="aqua-grey")
        img = r.render(cam, [Target("a", pose, grey)], 0.0, np.random.default_rng(0)).image
        assert 30 < img[CAM.height // 2, CAM.width // 2 + 8].min() and img.max() < 255
        patch = img[CAM.height // 2 - 3 : CAM.height // 2 + 4, CAM.width // 2 + 6 : CAM.width // 2 + 13].astype(float)
        means.append(((patch / 255.0) ** 2).mean(axis=(0, 1)) / gain)  # undo gamma 2 and exposure
    ratio = means[1] / means[0]
    assert ratio == pytest.approx(np.exp(-water.beta_d * 1.5), rel=0.06)
    assert np.all(np.diff(water.transmission(np.array([1.0, 2.0, 4.0])), axis=0) < 0)  # falls with range
    if water_type in ("I", "II"):
        assert ratio[2] < ratio[1] < ratio[0]  # red (index 2, BGR) is lost first in oceanic water


def _world(seed: int) -> World:
    robots = [RobotSpec("aqua-0", 0, "leader", BodySettings(appearance="aqua-red")), RobotSpec("aqua-1", 1)]
    return World(SimulationSettings(background="reef", depth_m=5.0, floor_depth_m=8.0), robots, seed=seed)


def test_same_seed_same_bytes_and_other_seed_other_bytes() -> None:
    frames = []
    for seed in (7, 7, 8):
        w = _world(seed)
        out = []
        for _ in range(3):
            w.step({}, 0.1)
            out.append(w.render("aqua-1").jpeg)
        frames.append(out)
    assert frames[0] == frames[1]
    assert frames[0] != frames[2]


def test_world_view_has_the_leader_ahead_with_a_sane_box() -> None:
    w = _world(1)
    v = w.render("aqua-1")
    assert v.image.shape == (240, 320, 3) and v.image.dtype == np.uint8
    t = v.ahead("aqua-0")
    assert t is not None and abs(t.box.cx - 0.5) < 0.05 and 0.2 < t.box.w < 0.5
    assert t.range_m == pytest.approx(SimulationSettings().spacing_m - CAM.mount_offset[0], abs=0.05)
    assert v.ahead("aqua-9") is None
    assert np.array_equal(decode_jpeg(v.jpeg), v.image)


def test_jpeg_round_trip_and_bad_bytes() -> None:
    img = (np.arange(240 * 320 * 3) % 251).astype(np.uint8).reshape(240, 320, 3)
    assert decode_jpeg(encode_jpeg(img, 95)).shape == img.shape
    with pytest.raises(ValueError, match="not a decodable JPEG"):
        decode_jpeg(b"nope")


def test_underwater_colour_loses_red_and_is_blue_green() -> None:
    """Open water in oceanic and coastal types is blue-green, with red the weakest channel."""
    for water_type in ("IB", "II", "1C"):
        r = Renderer(CAM, Water.of_type(water_type), background="open")
        img = r.render(CameraPose.looking([0, 0, -6], 0.0), [], 0.0, np.random.default_rng(0)).image
        b, g, red = img.reshape(-1, 3).mean(axis=0)
        assert red < g and red < b, water_type


def test_foreground_pastes_over_a_background() -> None:
    r = Renderer(CAM, Water.of_type("II"), background="seafloor", floor_depth=9.0)
    cam = CameraPose.looking([0, 0, -6], 0.0, pitch=-0.3)
    bg = r.render(cam, [], 0.0, np.random.default_rng(0))
    fg = r.foreground(cam, [Target("a", Pose(x=2.0, z=-6.5))], 0.0, np.random.default_rng(1))
    out = r.composite(bg.image, fg, np.random.default_rng(2))
    assert bg.truth == {} and "a" in fg.truth
    inside = fg.alpha > 0.99
    assert inside.sum() > 500
    assert np.abs(out[~(fg.alpha > 0)].astype(int) - bg.image[~(fg.alpha > 0)]).max() == 0
    assert np.abs(out[inside].astype(int) - bg.image[inside]).mean() > 3


def test_snow_cell_cache_gives_the_frame_of_a_fresh_renderer() -> None:
    """The marine-snow particles are cached per block of cells; a warm cache (same block, or after
    another block) must give the frame an uncached renderer gives."""
    fx = dataclasses.replace(EffectSettings(), noise=False, jpeg=False, marine_snow=3.0)

    def renderer() -> Renderer:
        return Renderer(CAM, Water.of_type("IB"), background="seafloor", effects=fx, floor_depth=9.0, seed=4)

    here = CameraPose.looking([0.0, 0.0, -6.0], yaw=0.2, pitch=-0.2)
    there = CameraPose.looking([7.0, -3.0, -5.0], yaw=1.0)
    targets = [Target("a", Pose(x=2.0, z=-6.3, yaw=0.4))]
    fresh = renderer().render(here, targets, 0.5, np.random.default_rng(0)).image
    warm = renderer()
    warm.render(there, targets, 0.5, np.random.default_rng(0))
    after_other = warm.render(here, targets, 0.5, np.random.default_rng(0)).image
    again = warm.render(here, targets, 0.5, np.random.default_rng(0)).image
    assert np.array_equal(fresh, after_other) and np.array_equal(fresh, again)


@pytest.mark.parametrize("background", ["seafloor", "reef"])
def test_the_floor_repeats_with_its_tile_wherever_the_camera_is(background: str) -> None:
    """Texture coordinates wrap in the fixed-point map; a camera whole tiles away sees the same floor."""
    fx = dataclasses.replace(EffectSettings(), noise=False, jpeg=False, marine_snow=0.0)
    r = Renderer(CAM, Water.of_type("IB"), background=background, effects=fx, floor_depth=9.0, seed=2)
    period = 512 * 0.02
    a = r.render(CameraPose.looking([0.3, -0.2, -6.0], 0.3, pitch=-0.4), [], 0.25, np.random.default_rng(0)).image
    b = r.render(
        CameraPose.looking([0.3 + 3 * period, -0.2 - 2 * period, -6.0], 0.3, pitch=-0.4),
        [],
        0.25,
        np.random.default_rng(0),
    ).image
    assert a.std() > 3  # there is a textured floor in view
    assert np.abs(a.astype(int) - b).mean() < 0.05


ROW_CASES = [
    (CameraPose.looking([0.0, 0.0, -6.0], yaw=0.0), "reef"),  # floor below the horizon, robot across it
    (CameraPose.looking([0.0, 0.0, -6.0], yaw=0.3, pitch=0.35, roll=0.5), "seafloor"),  # rolled, floor in a corner
    (CameraPose.looking([0.0, 0.0, -4.0], yaw=0.0, pitch=1.2), "surface"),  # Snell's window
    (CameraPose.looking([0.0, 0.0, -6.0], yaw=0.0, pitch=0.6), "open"),  # no background radiance at all
]


@pytest.mark.parametrize(("cam", "background"), ROW_CASES)
def test_skipping_rows_without_signal_gives_the_frame_of_full_passes(
    monkeypatch, cam: CameraPose, background: str
) -> None:
    """Texture lookups skip rows with no floor, attenuation and forward scatter rows with no signal;
    the frame must be the one the passes over every row give."""
    fx = dataclasses.replace(EffectSettings(), noise=False, jpeg=False)
    r = Renderer(CAM, Water.of_type("II"), background=background, effects=fx, floor_depth=9.0, seed=1)
    targets = [Target("a", Pose(x=2.0, y=0.2, z=cam.position[2] + 0.3, yaw=0.5))]
    fast = r.render(cam, targets, 0.7, np.random.default_rng(0))
    water = Renderer._water
    monkeypatch.setattr(Renderer, "_floor_rows", lambda self, down: (0, self.camera.height))
    monkeypatch.setattr(Renderer, "_water", lambda self, *a, rows=None, **k: water(self, *a, rows=None, **k))
    full = r.render(cam, targets, 0.7, np.random.default_rng(0))
    assert np.array_equal(fast.image, full.image) and np.array_equal(fast.range_m, full.range_m)


def test_floor_rows_cover_every_row_the_upsampled_floor_reaches() -> None:
    r = Renderer(CAM, Water.of_type("II"), background="seafloor")
    lh, lw = r._lo_shape
    rng = np.random.default_rng(5)
    for _ in range(200):
        down = np.zeros((lh, lw), bool)
        j0 = int(rng.integers(0, lh))
        down[j0 : j0 + int(rng.integers(1, lh)), int(rng.integers(0, lw))] = True
        reached = np.flatnonzero(cv2.resize(down.astype(np.float32), (CAM.width, CAM.height)).max(axis=1) > 0)
        y0, y1 = r._floor_rows(down)
        assert y0 <= reached.min() and reached.max() < y1
    assert r._floor_rows(np.zeros((lh, lw), bool)) == (0, 0)


@pytest.mark.parametrize("background", ["seafloor", "reef"])
def test_a_camera_under_the_floor_renders_a_finite_frame(background: str) -> None:
    """A pose below the sea floor (no world makes one) is water with no floor, not overflowed planes."""
    r = Renderer(CAM, Water.of_type("II"), background=background, floor_depth=5.0, seed=1)
    with np.errstate(all="raise"):
        out = r.render(CameraPose.looking([0.0, 0.0, -9.0], 0.0, pitch=-0.5), [], 0.0, np.random.default_rng(0))
    assert out.image.dtype == np.uint8 and np.isfinite(out.range_m).all() and (out.range_m > 0).all()


def test_a_camera_lifted_out_of_the_water_is_rendered_from_just_below_the_surface() -> None:
    """A body at the surface pitched up lifts its camera above z = 0; every ray up then met the
    surface behind the camera: negative ranges, and in turbid water e^(β·66 m) overflowed and the
    image became NaN (seen in a 9C convoy at 72 s)."""
    r = Renderer(CAM, Water.of_type("9C"), background="open", seed=3)
    lifted = CameraPose.looking([0.0, 0.0, 0.02], yaw=0.0, pitch=0.05)
    just_below = CameraPose.looking([0.0, 0.0, -SURFACE_CLEARANCE_M], yaw=0.0, pitch=0.05)
    target = [Target("a", Pose(x=1.5, z=-0.3), STILL)]
    shot = r.render(lifted, target, 0.0, np.random.default_rng(0))
    ref = r.render(just_below, target, 0.0, np.random.default_rng(0))
    assert shot.range_m.min() >= 0.0
    assert np.array_equal(shot.image, ref.image) and shot.truth == ref.truth
    deep = CameraPose.looking([0.0, 0.0, -3.0], yaw=0.0)
    assert submerged(deep) is deep
