"""Settings of the simulated world: bodies and cameras (robot TOML), water, currents, mission (topology TOML).

Conventions used throughout ``convoy.sim``: the world frame is x north/forward, y west/left, z up
(depth = −z, in metres); a body frame is x forward, y left, z up. Attitude is yaw (about z,
positive turning left / counter-clockwise seen from above), pitch (positive nose up) and roll
(positive right side down). A :class:`convoy.types.Command` is read in the same frame: ``yaw_rate``
> 0 turns left, ``pitch_rate`` > 0 pitches the nose up, ``vertical`` > 0 rises.

Every field has a default, so an empty ``[body]``, ``[camera]`` or ``[simulation]`` table is valid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from convoy.settings import setting

APPEARANCES = ("aqua-red", "aqua-yellow", "aqua-grey", "aqua-sensor-pack")
"""Robot appearance variants: the red/white Aqua of the SUIM photograph, a yellow and a silver-grey
shell, and a yellow shell with an extra sensor pack on top (the paper's field-trial change)."""

WATER_TYPES = ("I", "IA", "IB", "II", "III", "1C", "3C", "5C", "7C", "9C")
"""Jerlov water types: oceanic I (clearest) … III, coastal 1C … 9C (most turbid)."""

BACKGROUNDS = ("seafloor", "reef", "open", "surface")
"""Scene kinds: sandy sea floor, reef-like clutter on the floor, open water with no floor in view,
and shallow water under the surface (Snell's window, strong caustics)."""

MANOEUVRES = ("turn", "depth", "straight", "waypoints", "figure8")


@dataclass(frozen=True)
class BodySettings:
    """The robot's body (robot TOML ``[body]``): an emulated Aqua 5-DOF autopilot on a rigid body.

    Each commanded DOF (yaw, pitch and roll rate, forward and vertical speed) is saturated to its
    limit and followed with a first-order lag ``tau_*``. Forward speed also feels quadratic drag
    (``½ρC_dA/m_eff``; the thrust feeds it forward so a held command still reaches its speed) and loses
    ``turn_speed_loss`` of itself at the full yaw rate. Roll (and optionally pitch) is pulled back to
    level by ``roll_restoring``/``pitch_restoring`` (1/s), like Aqua's passive and autopilot stability.
    The flippers beat at ``gait_hz`` (visible to cameras and a small body wobble); ``appearance`` and
    ``scale`` choose the robot model the renderer draws.
    """

    max_forward: float = setting(1.0, gt=0, le=3.0, doc="forward speed limit, m/s")
    max_reverse: float = setting(0.3, ge=0, le=3.0, doc="backward speed limit, m/s")
    max_vertical: float = setting(0.4, ge=0, le=2.0, doc="vertical speed limit (up or down), m/s")
    max_yaw_rate: float = setting(0.8, gt=0, le=4.0, doc="yaw rate limit, rad/s")
    max_pitch_rate: float = setting(0.8, ge=0, le=4.0, doc="pitch rate limit, rad/s")
    max_roll_rate: float = setting(1.2, ge=0, le=6.0, doc="roll rate limit, rad/s")
    max_pitch_deg: float = setting(60.0, ge=0, le=85.0, doc="pitch is held within ±this, degrees")
    max_roll_deg: float = setting(60.0, ge=0, le=180.0, doc="roll is held within ±this, degrees")
    tau_forward: float = setting(1.2, gt=0, le=20, doc="forward-speed response time constant, s")
    tau_vertical: float = setting(1.0, gt=0, le=20, doc="vertical-speed response time constant, s")
    tau_yaw: float = setting(0.4, gt=0, le=10, doc="yaw-rate response time constant, s")
    tau_pitch: float = setting(0.4, gt=0, le=10, doc="pitch-rate response time constant, s")
    tau_roll: float = setting(0.3, gt=0, le=10, doc="roll-rate response time constant, s")
    mass_kg: float = setting(16.0, gt=0, le=500, doc="dry mass, kg (Aqua ≈ 16 kg)")
    added_mass: float = setting(0.15, ge=0, le=3, doc="surge added mass as a fraction of the mass")
    drag_coefficient: float = setting(1.1, ge=0, le=3, doc="surge drag coefficient C_d")
    frontal_area_m2: float = setting(0.06, gt=0, le=2, doc="frontal area for drag, m²")
    turn_speed_loss: float = setting(0.2, ge=0, le=1, doc="fraction of forward speed lost at the full yaw rate")
    roll_restoring: float = setting(0.5, ge=0, le=20, doc="rate at which roll returns to level, 1/s")
    pitch_restoring: float = setting(0.0, ge=0, le=20, doc="rate at which pitch returns to level, 1/s")
    command_timeout_s: float = setting(
        0.5, gt=0, le=10, doc="with no new command for this long the body coasts to a stop"
    )
    gait_hz: float = setting(2.5, ge=1.0, le=3.0, doc="flipper beat frequency, Hz")
    flipper_amplitude_deg: float = setting(25.0, ge=0, le=60, doc="flipper oscillation amplitude, degrees")
    gait_wobble_deg: float = setting(1.0, ge=0, le=10, doc="body pitch/roll wobble at the gait frequency, degrees")
    appearance: str = setting("aqua-yellow", choices=APPEARANCES, doc="robot model variant the renderer draws")
    scale: float = setting(1.0, ge=0.5, le=2.0, doc="size of the robot model relative to Aqua (0.65 m long)")

    @property
    def drag_per_m(self) -> float:
        """Quadratic surge drag per unit effective mass, ½ρC_dA/(m(1+added)), in 1/m."""
        return (
            0.5
            * 1025.0
            * self.drag_coefficient
            * self.frontal_area_m2
            * self.scale**2
            / (self.mass_kg * (1.0 + self.added_mass))
        )

    def wobble(self, t: float, phase: float = 0.0) -> tuple[float, float]:
        """The (roll, pitch) the gait adds to the body's attitude at time ``t`` (s), radians."""
        wob = math.radians(self.gait_wobble_deg)
        ph = 2 * math.pi * self.gait_hz * t + phase
        return wob * math.sin(ph), 0.6 * wob * math.cos(ph)


@dataclass(frozen=True)
class CameraSettings:
    """The front camera (robot TOML ``[camera]``): pinhole, square pixels, in-water field of view.

    ``mount_offset`` is the optical centre in the body frame (x forward, y left, z up, metres);
    ``mount_pitch_deg`` tilts it (positive up). ``exposure_ms`` sets motion blur; ``full_well`` and
    ``read_noise`` set the Poisson–Gaussian sensor noise; ``jpeg_quality`` the encoding of frames.
    """

    width: int = setting(320, ge=32, le=4096)
    height: int = setting(240, ge=32, le=4096)
    hfov_deg: float = setting(74.0, gt=10, lt=170, doc="horizontal field of view in water, degrees")
    rate_hz: float = setting(15.0, gt=0, le=120, doc="frame rate, Hz")
    mount_offset: tuple[float, ...] = setting((0.33, 0.0, 0.02), length=3, doc="camera position in the body frame, m")
    mount_pitch_deg: float = setting(0.0, ge=-60, le=60, doc="camera tilt, degrees (positive up)")
    jpeg_quality: int = setting(85, ge=10, le=100, doc="JPEG quality of published frames")
    exposure_ms: float = setting(10.0, ge=0, le=100, doc="exposure time for motion blur, ms")
    full_well: float = setting(4000.0, ge=100, le=100000, doc="photo-electrons at white, for shot noise")
    read_noise: float = setting(0.008, ge=0, le=0.2, doc="read noise standard deviation, fraction of white")

    @property
    def focal_px(self) -> float:
        """Focal length in pixels from the horizontal field of view."""

        return self.width / 2.0 / math.tan(math.radians(self.hfov_deg) / 2.0)


@dataclass(frozen=True)
class EffectSettings:
    """``[simulation.effects]``: which parts of underwater image formation are drawn, and how strongly."""

    attenuation: bool = setting(True, doc="per-channel direct attenuation with range")
    backscatter: bool = setting(True, doc="veiling light added with range")
    forward_scatter: bool = setting(True, doc="range-dependent blur of the direct signal")
    marine_snow: float = setting(1.0, ge=0, le=5, doc="marine-snow density relative to the default (0 = none)")
    caustics: bool = setting(True, doc="sunlight caustics on upward faces, fading with depth")
    motion_blur: bool = setting(True, doc="blur from the camera's own motion during the exposure")
    noise: bool = setting(True, doc="Poisson–Gaussian sensor noise")
    vignetting: float = setting(0.25, ge=0, le=1, doc="corner darkening (cos⁴ fall-off strength)")
    jpeg: bool = setting(True, doc="frames carry JPEG artefacts at the camera's quality")
    white_balance: float = setting(0.35, ge=0, le=1, doc="partial white balance toward neutral (0 = none)")
    exposure: float = setting(0.5, gt=0, le=1, doc="auto-exposure target for the brightest veiling channel")


@dataclass(frozen=True)
class CurrentSettings:
    """``[simulation.currents]``: water velocity = constant + Ornstein–Uhlenbeck part, scaled by depth.

    Each world axis of the random part is an independent OU process with stationary standard
    deviation ``sigma`` and correlation time ``tau_s`` (exactly discretised, so the mean is
    ``velocity`` and the variance ``sigma²`` at any step size). ``profile_depths``/``profile_factors`` give a depth profile,
    linearly interpolated (held beyond the ends), multiplying the whole current at a body's depth;
    empty means uniform with depth.
    """

    velocity: tuple[float, ...] = setting((0.05, 0.02, 0.0), length=3, doc="constant current, world x y z, m/s")
    sigma: tuple[float, ...] = setting((0.03, 0.03, 0.005), ge=0, le=2, length=3, doc="random part std per axis, m/s")
    tau_s: float = setting(20.0, gt=0, le=3600, doc="correlation time of the random part, s")
    profile_depths: tuple[float, ...] = setting((), ge=0, doc="depths of the profile points, increasing, m")
    profile_factors: tuple[float, ...] = setting((), ge=0, doc="current scale factor at each profile depth")

    def __post_init__(self) -> None:
        d = self.profile_depths
        if len(d) != len(self.profile_factors):
            raise ValueError(
                f"profile_factors must have one factor per profile depth ({len(d)}), got {len(self.profile_factors)}"
            )
        if any(b <= a for a, b in zip(d, d[1:])):
            raise ValueError(f"profile_depths must increase, got {list(d)}")


@dataclass(frozen=True)
class ManoeuvreSettings:
    """One manoeuvre of the leader's script (``[[simulation.mission.manoeuvres]]``).

    - ``turn``: yaw at ``yaw_rate`` for ``duration_s`` while swimming at ``speed`` (0 = in place).
    - ``depth``: swim at ``speed`` while moving vertically at ``vertical`` m/s; successive depth
      manoeuvres alternate down and up so the mission's depth stays bounded.
    - ``straight``: swim at ``speed``.
    - ``waypoints``: ``count`` random waypoints within ``radius_m`` of the start, reached by dead
      reckoning of the mission's own commands, turning at most at ``yaw_rate``; ``duration_s`` bounds it.
    - ``figure8``: two circles of opposite sense at ``speed`` and ``yaw_rate`` (duration = 4π/yaw_rate,
      ``duration_s`` ignored).

    ``repeat`` runs it that many times in a row; ``jitter`` varies rates and speeds by ±that fraction
    per run (drawn from the mission's seed).
    """

    kind: str = setting("straight", choices=MANOEUVRES)
    duration_s: float = setting(20.0, gt=0, le=3600)
    speed: float = setting(0.6, ge=0, le=2.0, doc="forward speed, m/s")
    yaw_rate: float = setting(0.2, ge=-2.0, le=2.0, doc="yaw rate, rad/s (positive left)")
    vertical: float = setting(0.15, ge=0, le=1.0, doc="vertical speed magnitude for depth changes, m/s")
    count: int = setting(3, ge=1, le=100, doc="waypoints per run")
    radius_m: float = setting(8.0, gt=0, le=1000, doc="waypoints are drawn within this radius, m")
    repeat: int = setting(1, ge=1, le=1000)
    jitter: float = setting(0.1, ge=0, le=0.5)


DEFAULT_MISSION = (
    ManoeuvreSettings(kind="straight", duration_s=20.0, speed=0.6),
    ManoeuvreSettings(kind="turn", duration_s=4.0, speed=0.0, yaw_rate=0.2),
    ManoeuvreSettings(kind="straight", duration_s=15.0, speed=0.65),
    ManoeuvreSettings(kind="depth", duration_s=12.0, speed=0.5, vertical=0.15),
    ManoeuvreSettings(kind="turn", duration_s=15.0, speed=0.5, yaw_rate=-0.2),
    ManoeuvreSettings(kind="figure8", speed=0.5, yaw_rate=0.25),
    ManoeuvreSettings(kind="straight", duration_s=15.0, speed=0.7),
    ManoeuvreSettings(kind="depth", duration_s=12.0, speed=0.5, vertical=0.15),
    ManoeuvreSettings(kind="waypoints", duration_s=90.0, speed=0.55, yaw_rate=0.25, count=3, radius_m=8.0),
    ManoeuvreSettings(kind="turn", duration_s=4.0, speed=0.0, yaw_rate=-0.25),
)
"""The default leader script (≈ 240 s, looped): straight swims at 0.6–0.7 m/s, short turns in place
(≤ 60°: a leader turning round in place would swim back into followers that never reverse), turns
while swimming, two depth changes, a figure eight and random waypoints; yaw rates ≤ 0.25 rad/s."""


@dataclass(frozen=True)
class MissionSettings:
    """``[simulation.mission]``: the leader's open-loop script; ``loop`` restarts it at the end."""

    manoeuvres: tuple[ManoeuvreSettings, ...] = setting(DEFAULT_MISSION)
    loop: bool = setting(True, doc="start the script again when it ends (otherwise stop)")
    ramp_s: float = setting(1.5, ge=0, le=30, doc="slew limit: a change of 0.3 rad/s or 0.7 m/s takes this long, s")


@dataclass(frozen=True)
class SimulationSettings:
    """The simulated world of a topology (topology TOML ``[simulation]``).

    Robots start in a line along world x at ``depth_m``, rank 0 in front at the origin and rank k at
    x = −k·``spacing_m``, all heading +x. ``floor_depth_m`` is the water depth (sea floor); the
    ``background`` kind selects its texture or removes it (``open``); ``surface`` also puts the
    robots near the surface. ``water`` is a Jerlov type; ``turbidity`` scales its scattering.
    """

    seed: int = setting(0, ge=0)
    physics_hz: float = setting(100.0, ge=10, le=2000, doc="fixed integration rate, Hz")
    water: str = setting("II", choices=WATER_TYPES, doc="Jerlov water type")
    turbidity: float = setting(1.0, gt=0, le=5, doc="scale on the water type's scattering coefficient")
    depth_m: float = setting(5.0, ge=0.3, le=200, doc="start depth of the robots, m")
    floor_depth_m: float = setting(8.0, gt=0.5, le=10000, doc="depth of the sea floor, m")
    background: str = setting("seafloor", choices=BACKGROUNDS)
    spacing_m: float = setting(1.75, gt=0.3, le=20, doc="initial distance between consecutive robots, m")
    lateral_jitter_m: float = setting(0.0, ge=0, le=5, doc="random initial sideways offset per follower, m")
    visibility_contrast: float = setting(0.02, gt=0, lt=1, doc="a robot is 'in view' while its contrast exceeds this")
    effects: EffectSettings = setting(EffectSettings())
    currents: CurrentSettings = setting(CurrentSettings())
    mission: MissionSettings = setting(MissionSettings())

    def __post_init__(self) -> None:
        if self.floor_depth_m <= self.depth_m:
            raise ValueError(f"floor_depth_m ({self.floor_depth_m}) must be deeper than depth_m ({self.depth_m})")
