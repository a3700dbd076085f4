"""Settings of the simulated world: bodies and cameras (robot TOML), water, currents, mission (topology TOML)."""

from __future__ import annotations

from dataclasses import dataclass

from convoy.settings import setting


@dataclass(frozen=True)
class BodySettings:
    """The robot's body: 5-DOF response lags, saturation and drag (robot TOML ``[body]``)."""

    max_forward: float = setting(1.0, gt=0, le=3.0, doc="forward speed limit, m/s")


@dataclass(frozen=True)
class CameraSettings:
    """The front camera (robot TOML ``[camera]``)."""

    width: int = setting(320, ge=32, le=4096)
    height: int = setting(240, ge=32, le=4096)
    hfov_deg: float = setting(74.0, gt=10, lt=170)
    rate_hz: float = setting(15.0, gt=0, le=120)


@dataclass(frozen=True)
class SimulationSettings:
    """The simulated world of a topology (topology TOML ``[simulation]``)."""

    seed: int = setting(0, ge=0)
