"""Settings of the visual servo (robot TOML ``[servo]``)."""

from __future__ import annotations

from dataclasses import dataclass

from convoy.settings import setting


@dataclass(frozen=True)
class ServoSettings:
    """The image-based visual servo of the paper's §V."""

    rate_hz: float = setting(10.0, gt=0, le=100)
    desired_area: float = setting(0.5, gt=0, le=1, doc="desired box area as a fraction of the image")
    stop_after_s: float = setting(2.0, gt=0, le=60)
