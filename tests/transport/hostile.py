"""Helpers of the hostile-input tests: payloads an attacker would send, and process measurements."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import msgpack
import numpy as np

from convoy.wire import CameraFrame, CommandMsg, State, Telemetry, encode


def nested(depth: int) -> bytes:
    """A msgpack value nested ``depth`` arrays deep (msgpack's own packer refuses to build one)."""
    return b"\x91" * depth + b"\xc0"


def with_nested_field(msg: State | Telemetry | CameraFrame | CommandMsg, field: str, depth: int) -> bytes:
    """A valid message's map with one field replaced by a ``depth``-deep nested value (header fields too)."""
    obj = msgpack.unpackb(encode(msg), raw=False)
    assert field in obj, field
    out = bytearray(b"\xde" + len(obj).to_bytes(2, "big"))  # map16
    for k, v in obj.items():
        out += msgpack.packb(k) + (nested(depth) if k == field else msgpack.packb(v, use_bin_type=True))
    return bytes(out)


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for pid {pid}")


def image_bomb(kind: str) -> bytes:
    """A 10000×10000 PNG or an 8000×8000 JPEG: small on the wire, hundreds of MB once decoded."""
    if kind == "png":
        return cv2.imencode(".png", np.zeros((10000, 10000), np.uint8))[1].tobytes()
    return cv2.imencode(".jpg", np.zeros((8000, 8000), np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 10])[1].tobytes()


class Arrivals:
    """Arrival times of samples (a Zenoh callback); ``max_gap`` between consecutive ones."""

    def __init__(self) -> None:
        self.times: list[float] = []

    def __call__(self, _sample: object) -> None:
        self.times.append(time.monotonic())

    def max_gap(self, start: float, end: float) -> float:
        ts = [start, *[t for t in self.times if start <= t <= end], end]
        return max(b - a for a, b in zip(ts, ts[1:]))
