"""The wire contract (DESIGN §3): key expressions and msgpack messages with strict validation."""

from convoy.wire.messages import (
    SCHEMA_VERSION,
    BodyPose,
    CameraFrame,
    CommandMsg,
    Message,
    State,
    Telemetry,
    TruthBox,
    WireError,
    WorldTruth,
    decode,
    encode,
)

__all__ = [
    "SCHEMA_VERSION",
    "BodyPose",
    "CameraFrame",
    "CommandMsg",
    "Message",
    "State",
    "Telemetry",
    "TruthBox",
    "WireError",
    "WorldTruth",
    "decode",
    "encode",
]
