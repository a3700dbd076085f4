"""Settings of perception: which detector and how the box tracker behaves (robot TOML)."""

from __future__ import annotations

from dataclasses import dataclass

from convoy.settings import setting


@dataclass(frozen=True)
class DetectorSettings:
    """``[detector]``: the detector chosen by name from the registry, and its weights."""

    name: str = setting("reduced_yolo")
    weights: str = setting("", doc="path to weights; empty = the shipped weights for this detector")
    backend: str = setting("onnx", choices=("torch", "onnx"))
    threads: int = setting(1, ge=1, le=64)
    confidence: float = setting(0.5, ge=0, le=1)


@dataclass(frozen=True)
class TrackerSettings:
    """``[tracker]``: the Kalman box tracker."""

    name: str = setting("kalman")
    drop_after_s: float = setting(2.0, gt=0, le=60)
