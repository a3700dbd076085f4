"""Settings of the visual servo (robot TOML ``[servo]`` and its sub-tables).

The servo of the paper's §V: the box centre's horizontal error drives the yaw rate through a PID,
the vertical error drives the vertical speed (depth), the area error drives the forward speed,
which is zero when the box is larger than desired; commands at 10 Hz; every command zero after 2 s
without a box. The extras mature controllers have (saturation, anti-windup, dead zones, rate limits,
log-area error, staged loss handling, bounded search, feed-forward) are settings here; with
``search.enabled = false``, ``coast_decay = false``, ``align_full = 0``, ``feedforward.enabled = false``
and ``area_error = "linear"`` the servo is the paper's.

Errors are in image fractions: ``ex = cx − ½`` (image widths, + right), ``ey = cy − ½`` (image
heights, + down); the area error is ``(A* − A)/A*`` (linear) or ``½·ln(A*/A)`` (log: the relative
range error, since the area goes as 1/range²), + when the robot ahead is too far.
"""

from __future__ import annotations

from dataclasses import dataclass

from convoy.settings import setting


@dataclass(frozen=True)
class PIDSettings:
    """One axis: a PID with filtered derivative, conditional-integration anti-windup and limits."""

    kp: float = setting(1.0, ge=0, doc="proportional gain, output units per unit error")
    ki: float = setting(0.0, ge=0, doc="integral gain, output units per unit error per second")
    kd: float = setting(0.0, ge=0, doc="derivative gain, output units per unit error rate")
    derivative_n: float = setting(5.0, gt=0, le=100, doc="derivative filter: time constant kd/(kp·N)")
    integral_limit: float = setting(0.5, ge=0, doc="|ki·∫e| is kept within this (output units)")
    dead_zone: float = setting(0.0, ge=0, le=1, doc="errors within ±dead_zone count as zero (continuous)")
    max_output: float = setting(1.0, gt=0, doc="saturation: |output| ≤ this")
    rate_limit: float = setting(0.0, ge=0, doc="the output changes by at most this per second; 0 = unlimited")


@dataclass(frozen=True)
class SearchSettings:
    """``[servo.search]``: what to do after the track is lost (off = the paper: stop)."""

    enabled: bool = setting(False, doc="turn towards where the robot ahead was last seen instead of stopping")
    yaw_rate: float = setting(0.3, gt=0, le=3, doc="search turn rate, rad/s, towards the side of the last box")
    forward: float = setting(0.0, ge=0, le=1, doc="forward speed while searching, m/s")
    duration_s: float = setting(6.0, gt=0, le=120, doc="search at most this long after the loss, then stop")


@dataclass(frozen=True)
class FeedForwardSettings:
    """``[servo.feedforward]``: add the robot ahead's own speed and turn rate (vision stays primary)."""

    enabled: bool = setting(False)
    forward_gain: float = setting(1.0, ge=0, le=2, doc="fraction of the robot ahead's forward speed added")
    yaw_gain: float = setting(0.5, ge=0, le=2, doc="fraction of the robot ahead's yaw rate added")
    max_age_s: float = setting(0.5, gt=0, le=10, doc="ignore a state of the robot ahead older than this")
    ramp_s: float = setting(2.0, ge=0, le=30, doc="feed-forward ramps in over this long after a track starts")


@dataclass(frozen=True)
class ServoSettings:
    """``[servo]``: the image-based visual servo of the paper's §V (see the module docstring).

    ``desired_area`` defaults to 0.06 of the image: the simulated Aqua (about 0.65 × 0.45 m with its
    flippers) fills that at about 1.7 m behind with the default 74° camera, the convoy spacing of the
    simulation. The paper's ocean trial used 0.5 with a robot ahead at well under a metre.
    """

    rate_hz: float = setting(10.0, gt=0, le=100, doc="command rate (the paper's 10 Hz)")
    desired_area: float = setting(0.06, gt=0, le=1, doc="desired box area as a fraction of the image")
    area_error: str = setting("log", choices=("linear", "log"), doc="linear: (A*−A)/A*; log: ½·ln(A*/A)")
    stop_after_s: float = setting(2.0, gt=0, le=60, doc="every command zero this long after the last box")
    coast_decay: bool = setting(
        True, doc="scale commands down from coast_full_s to stop_after_s while the box is only predicted"
    )
    coast_full_s: float = setting(0.5, ge=0, le=60, doc="full gains while the box is at most this stale")
    align_full: float = setting(
        0.2,
        ge=0,
        le=1,
        doc="the area loop drives the robot forward at full gain only while the box centre is within this of the "
        "image centre in both axes (image fractions); beyond, its push falls to none at align_zero; 0 = off",
    )
    align_zero: float = setting(
        0.4, ge=0, le=1, doc="no forward push from the area loop with the box centre this far off centre"
    )
    yaw: PIDSettings = setting(
        PIDSettings(kp=1.6, ki=0.2, kd=0.15, integral_limit=0.2, dead_zone=0.01, max_output=0.8, rate_limit=3.0),
        doc="ex (image widths) → yaw rate (rad/s); the sign makes the robot turn towards the box",
    )
    vertical: PIDSettings = setting(
        PIDSettings(kp=1.0, ki=0.1, kd=0.0, integral_limit=0.1, dead_zone=0.02, max_output=0.4, rate_limit=1.0),
        doc="ey (image heights) → vertical speed (m/s, + up)",
    )
    forward: PIDSettings = setting(
        PIDSettings(kp=2.5, ki=0.4, kd=0.0, integral_limit=0.6, dead_zone=0.0, max_output=1.0, rate_limit=1.0),
        doc="area error → forward speed (m/s); never negative (no reversing). kp 2.5 (was 1.5): with 1.5 a follower "
        "lagged to about 2.5 m while the robot ahead sped up from rest to 0.6 m/s, beyond sight in 7C and 9C water; "
        "chosen on validation seeds 7000/7001 (docs/sweeps/servo-kp.md)",
    )
    search: SearchSettings = setting(SearchSettings())
    feedforward: FeedForwardSettings = setting(FeedForwardSettings())

    def __post_init__(self) -> None:
        if self.align_full and self.align_zero <= self.align_full:
            raise ValueError(f"servo.align_zero must be > servo.align_full ({self.align_full}), got {self.align_zero}")
        if self.coast_full_s > self.stop_after_s:
            raise ValueError(
                f"servo.coast_full_s must be ≤ servo.stop_after_s ({self.stop_after_s}), got {self.coast_full_s}"
            )
