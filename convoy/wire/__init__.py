"""The wire contract (DESIGN §3): key expressions and msgpack messages with strict validation."""

from convoy.wire.messages import (
    SCHEMA_VERSION,
    CameraFrame,
    CommandMsg,
    Message,
    State,
    Telemetry,
    Truth,
    WireError,
    decode,
    encode,
)

__all__ = [
    "SCHEMA_VERSION",
    "CameraFrame",
    "CommandMsg",
    "Message",
    "State",
    "Telemetry",
    "Truth",
    "WireError",
    "decode",
    "encode",
]
