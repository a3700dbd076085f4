"""Messages of the wire contract as frozen dataclasses with a strict msgpack codec.

Every payload is a msgpack map with the header ``v`` (schema version), ``kind``, ``sender``, ``seq``
and ``t`` (sender's clock, seconds), then the kind's own fields. Only msgpack's portable types are
used (maps, arrays, str, bin, int, float, bool, nil), so a decoder in any language reads every
message. :func:`decode` validates every field (type, range, finiteness, sizes) and raises
:class:`WireError` — and only that — for anything malformed: random bytes, truncated payloads,
unknown kinds, missing or extra fields, NaN, huge arrays.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from functools import cache
from typing import Any, ClassVar

import msgpack

from convoy.summary import summarize
from convoy.types import Box, Command, Detection, ServoErrors, Track
from convoy.vocab import NAME_PATTERN, ROLES, WIRE_MODES

SCHEMA_VERSION = 2
"""2: every structured field is a map with named fields (boxes, commands, tracks, poses, errors)."""

MAX_PAYLOAD = 8 * 1024 * 1024
"""Largest payload accepted (a raw 1280×720 frame fits)."""


class WireError(ValueError):
    """A payload is not a valid message; the text says which field and why."""


Check = Callable[[Any, str], Any]


def _fail(path: str, what: str, value: Any) -> WireError:
    return WireError(f"{path}: {what}, got {summarize(value)}")


def num(lo: float = -1e9, hi: float = 1e9) -> Check:
    """A finite number in [lo, hi] (ints accepted, returned as float)."""

    def check(v: Any, path: str) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise _fail(path, "must be a number", v)
        if not math.isfinite(v) or not lo <= v <= hi:
            raise _fail(path, f"must be finite and in [{lo}, {hi}]", v)
        return float(v)

    return check


def integer(lo: int = 0, hi: int = 2**63 - 1) -> Check:
    def check(v: Any, path: str) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise _fail(path, f"must be an integer in [{lo}, {hi}]", v)
        return v

    return check


def text(max_len: int = 64, pattern: str | None = None) -> Check:
    rx = re.compile(pattern) if pattern else None

    def check(v: Any, path: str) -> str:
        if not isinstance(v, str) or len(v) > max_len or (rx is not None and not rx.match(v)):
            raise _fail(
                path, f"must be a string of at most {max_len} characters" + (f" matching {pattern}" if rx else ""), v
            )
        return v

    return check


def choice(*allowed: str) -> Check:
    def check(v: Any, path: str) -> str:
        if v not in allowed:
            raise _fail(path, f"must be one of {', '.join(allowed)}", v)
        return v

    return check


def flag(v: Any, path: str) -> bool:
    if not isinstance(v, bool):
        raise _fail(path, "must be true or false", v)
    return v


def blob(max_len: int) -> Check:
    def check(v: Any, path: str) -> bytes:
        if not isinstance(v, (bytes, bytearray)) or len(v) > max_len:
            raise _fail(path, f"must be binary of at most {max_len} bytes", type(v).__name__)
        return bytes(v)

    return check


def optional(inner: Check) -> Check:
    def check(v: Any, path: str) -> Any:
        return None if v is None else inner(v, path)

    return check


def array(inner: Check, max_len: int, exact: int | None = None) -> Check:
    def check(v: Any, path: str) -> tuple:
        if not isinstance(v, (list, tuple)) or len(v) > max_len or (exact is not None and len(v) != exact):
            size = f"exactly {exact}" if exact is not None else f"at most {max_len}"
            raise _fail(path, f"must be an array of {size} items", v)
        return tuple(inner(x, f"{path}[{i}]") for i, x in enumerate(v))

    return check


def mapping(key: Check, value: Check, max_len: int) -> Check:
    def check(v: Any, path: str) -> dict:
        if not isinstance(v, dict) or len(v) > max_len:
            raise _fail(path, f"must be a map of at most {max_len} entries", v)
        return {key(k, f"{path} key"): value(x, f"{path}.{k}") for k, x in v.items()}

    return check


def record(cls: Callable[..., Any], spec: Mapping[str, Check]) -> Check:
    """A map with exactly the keys of ``spec``, made into ``cls(**fields)`` (its own checks become WireErrors)."""
    fields_of = struct(spec)

    def check(v: Any, path: str) -> Any:
        values = fields_of(v, path)
        try:
            return cls(**values)
        except (TypeError, ValueError) as exc:
            raise WireError(f"{path}: {exc}") from None

    return check


def struct(spec: Mapping[str, Check]) -> Check:
    """A map with exactly the keys of ``spec``."""

    def check(v: Any, path: str) -> dict:
        if not isinstance(v, dict):
            raise _fail(path, "must be a map", v)
        extra = set(v) - set(spec)
        if extra:
            raise _fail(path, f"has unknown field {sorted(map(str, extra))[0]!r}", sorted(map(str, extra)))
        missing = [k for k in spec if k not in v]
        if missing:
            raise WireError(f"{path}: missing field {missing[0]!r}")
        return {k: c(v[k], f"{path}.{k}") for k, c in spec.items()}

    return check


ROBOT = text(64, NAME_PATTERN)
MODE = choice(*WIRE_MODES)
UNIT = num(-1.0, 2.0)  # normalised image coordinates, a little slack for boxes past the edge
BOX = record(Box, {"cx": UNIT, "cy": UNIT, "w": num(0.0, 3.0), "h": num(0.0, 3.0)})
_RATE = num(-100.0, 100.0)
COMMAND = record(Command, dict.fromkeys(("yaw_rate", "pitch_rate", "roll_rate", "forward", "vertical"), _RATE))


@cache
def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


def _plain(v: Any) -> Any:
    """A value in msgpack's portable types: dataclasses as maps, tuples as arrays (``asdict`` is 3× slower)."""
    if v is None or isinstance(v, (bool, int, float, str, bytes)):
        return v
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return {k: _plain(getattr(v, k)) for k in _field_names(type(v))}


@dataclass(frozen=True)
class Message:
    """Header fields every message carries."""

    KIND: ClassVar[str] = ""
    SPEC: ClassVar[dict[str, Check]] = {}

    sender: str
    seq: int
    t: float

    def body(self) -> dict[str, Any]:
        return {k: _plain(getattr(self, k)) for k in _field_names(type(self)) if k not in ("sender", "seq", "t")}


@dataclass(frozen=True)
class State(Message):
    """``robot/<id>/state`` at 10 Hz: who I am, whom I follow, what I do, how I am."""

    KIND: ClassVar[str] = "state"

    rank: int = 0
    role: str = "follower"
    mode: str = "starting"
    predecessor: str | None = None
    command: Command = Command()  # the last command: the robot ahead's speeds for feed-forward
    target_visible: bool = False
    invalid_rx: int = 0
    health: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Telemetry(Message):
    """``robot/<id>/telemetry`` per perception step: detection, track, servo errors, command, timings."""

    KIND: ClassVar[str] = "telemetry"

    mode: str = "starting"
    frame_stamp: float = 0.0
    detection: Detection | None = None  # the most confident detection of the frame
    track: Track | None = None  # the tracker's belief at the time of the command
    errors: ServoErrors = ServoErrors()
    command: Command = Command()
    timings_ms: dict[str, float] = field(default_factory=dict)
    counters: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class CameraFrame(Message):
    """``robot/<id>/camera``: one encoded frame and the time it was taken (``t`` is the stamp)."""

    KIND: ClassVar[str] = "camera"

    encoding: str = "jpeg"
    width: int = 0
    height: int = 0
    data: bytes = b""


@dataclass(frozen=True)
class CommandMsg(Message):
    """``robot/<id>/cmd``: the 5-DOF command (yaw, pitch, roll rates rad/s; forward, vertical m/s)."""

    KIND: ClassVar[str] = "cmd"

    command: Command = Command()
    mode: str = "stopped"


@dataclass(frozen=True, slots=True)
class BodyPose:
    """A robot's pose in the world frame (x forward, y left, z up; m) and attitude (rad)."""

    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float


@dataclass(frozen=True, slots=True)
class TruthBox:
    """Where ``target`` really is in ``observer``'s camera: its box, visible fraction and range (m)."""

    observer: str
    target: str
    box: Box
    visible: float
    range_m: float


@dataclass(frozen=True)
class WorldTruth(Message):
    """``sim/truth`` (world only; agents never read it): poses and ground-truth boxes."""

    KIND: ClassVar[str] = "truth"

    poses: dict[str, BodyPose] = field(default_factory=dict)
    observers: tuple[str, ...] = ()  # the robots whose camera rendered a frame stamped t
    boxes: tuple[TruthBox, ...] = ()


_HEALTH = mapping(text(32, NAME_PATTERN), num(-1e12, 1e12), 16)
_FINITE = num(-1e6, 1e6)
State.SPEC = {
    "rank": integer(0, 999_999),
    "role": choice(*ROLES),
    "mode": MODE,
    "predecessor": optional(ROBOT),
    "command": COMMAND,
    "target_visible": flag,
    "invalid_rx": integer(0),
    "health": _HEALTH,
}
Telemetry.SPEC = {
    "mode": MODE,
    "frame_stamp": num(-1e12, 1e12),
    "detection": optional(record(Detection, {"box": BOX, "confidence": num(0.0, 1.0)})),
    "track": optional(
        record(
            Track,
            {
                "box": BOX,
                "velocity": array(num(-1e3, 1e3), 4, exact=4),
                "stale_s": num(0.0, 1e6),
                "sigma": num(0.0, 1e3),
                "track_id": integer(0),
                "confidence": num(0.0, 1.0),
                "age_s": num(0.0, 1e9),
            },
        )
    ),
    "errors": record(ServoErrors, dict.fromkeys(("x", "y", "area"), num(-1e3, 1e3))),
    "command": COMMAND,
    "timings_ms": mapping(text(32, NAME_PATTERN), num(0, 1e7), 16),
    "counters": mapping(text(32, NAME_PATTERN), integer(0), 16),
}
CameraFrame.SPEC = {
    "encoding": choice("jpeg", "bgr8"),
    "width": integer(1, 8192),
    "height": integer(1, 8192),
    "data": blob(MAX_PAYLOAD),
}
CommandMsg.SPEC = {"command": COMMAND, "mode": MODE}
WorldTruth.SPEC = {
    "poses": mapping(ROBOT, record(BodyPose, dict.fromkeys(("x", "y", "z", "roll", "pitch", "yaw"), _FINITE)), 256),
    "observers": array(ROBOT, 256),
    "boxes": array(
        record(
            TruthBox,
            {"observer": ROBOT, "target": ROBOT, "box": BOX, "visible": num(0.0, 1.0), "range_m": num(0.0, 1e4)},
        ),
        4096,
    ),
}

KINDS: dict[str, type[Message]] = {cls.KIND: cls for cls in (State, Telemetry, CameraFrame, CommandMsg, WorldTruth)}
_HEADER = {"v": integer(0, 1000), "kind": text(16), "sender": ROBOT, "seq": integer(0), "t": num(-1e12, 1e12)}


def _pack(msg: Message) -> bytes:
    payload = {"v": SCHEMA_VERSION, "kind": msg.KIND, "sender": msg.sender, "seq": msg.seq, "t": msg.t, **msg.body()}
    return msgpack.packb(payload, use_bin_type=True)


def encode(msg: Message) -> bytes:
    """msgpack bytes of a message, validated (a bad message never leaves the process) and canonical:
    numeric fields are always floats, so every decoder sees one type per field."""
    return _pack(decode(_pack(msg), expect=type(msg)))


def decode(data: bytes | bytearray | memoryview, expect: type[Message] | None = None) -> Message:
    """Parse and validate a payload; raise :class:`WireError` for anything invalid.

    ``expect`` restricts the accepted kind (a state key carrying a command is an error). Whatever
    goes wrong while validating (``RecursionError`` on deep nesting, ``MemoryError``, a bug in a
    check) is a :class:`WireError` too: decoding can only fail one way.
    """
    try:
        return _decode(data, expect)
    except WireError:
        raise
    except Exception as exc:
        raise WireError(f"payload could not be validated: {type(exc).__name__}") from None


def _decode(data: bytes | bytearray | memoryview, expect: type[Message] | None) -> Message:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise WireError(f"payload must be bytes, got {type(data).__name__}")
    if len(data) > MAX_PAYLOAD:
        raise WireError(f"payload is {len(data)} bytes, more than the {MAX_PAYLOAD} allowed")
    try:
        obj = msgpack.unpackb(
            bytes(data),
            raw=False,
            strict_map_key=True,
            use_list=True,
            max_str_len=1 << 16,
            max_bin_len=MAX_PAYLOAD,
            max_array_len=1 << 14,
            max_map_len=1 << 12,
            max_ext_len=0,
        )
    except Exception as exc:  # msgpack raises many types (ExtraData, FormatError, ValueError, ...)
        raise WireError(f"payload is not msgpack: {type(exc).__name__}") from None
    if not isinstance(obj, dict):
        raise WireError(f"payload must be a msgpack map, got {type(obj).__name__}")
    header: dict[str, Any] = {}
    for k, check in _HEADER.items():
        if k not in obj:
            raise WireError(f"missing header field {k!r}")
        header[k] = check(obj[k], k)
    if header["v"] != SCHEMA_VERSION:
        raise WireError(f"v: schema version {header['v']} is not supported (this node speaks {SCHEMA_VERSION})")
    cls = KINDS.get(header["kind"])
    if cls is None:
        raise WireError(f"kind: unknown message kind {header['kind']!r}; known: {', '.join(KINDS)}")
    if expect is not None and cls is not expect:
        raise WireError(f"kind: expected {expect.KIND!r}, got {cls.KIND!r}")
    body = struct(cls.SPEC)({k: v for k, v in obj.items() if k not in _HEADER}, cls.KIND)
    return cls(sender=header["sender"], seq=header["seq"], t=header["t"], **body)
