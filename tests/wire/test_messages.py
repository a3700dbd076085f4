"""The wire codec: round trips, strict validation, and fuzzing that never crashes the decoder."""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from convoy.types import Box, Command, Detection, ServoErrors, Track
from convoy.wire import (
    BodyPose,
    CameraFrame,
    CommandMsg,
    State,
    Telemetry,
    TruthBox,
    WireError,
    WorldTruth,
    decode,
    encode,
    keys,
)

BOX = Box(0.5, 0.5, 0.2, 0.1)
VALID = [
    State(
        sender="aqua-1",
        seq=1,
        t=12.5,
        rank=1,
        mode="following",
        predecessor="aqua-0",
        command=Command(yaw_rate=0.1, forward=0.4),
    ),
    Telemetry(
        sender="aqua-2",
        seq=9,
        t=3.0,
        mode="searching",
        detection=Detection(BOX, 0.9),
        track=Track(BOX, (0.0, 0.01, 0.0, 0.0), 0.3, 0.01, 7, 0.9, 4.5),
        errors=ServoErrors(0.0, 0.0, 0.1),
        timings_ms={"detect": 2.5},
        counters={"corrupt_frames": 1},
    ),
    CameraFrame(sender="aqua-3", seq=4, t=1.0, encoding="jpeg", width=320, height=240, data=b"\xff\xd8" + b"x" * 100),
    CommandMsg(sender="aqua-1", seq=2, t=0.5, command=Command(0.2, 0.0, 0.0, 0.5, -0.1), mode="following"),
    WorldTruth(
        sender="world",
        seq=1,
        t=0.0,
        poses={"aqua-0": BodyPose(0, 0, -5, 0, 0, 0)},
        observers=("aqua-1",),
        boxes=(TruthBox("aqua-1", "aqua-0", Box(0.5, 0.5, 0.3, 0.2), 1.0, 1.8),),
    ),
]


@pytest.mark.parametrize("msg", VALID, ids=lambda m: m.KIND)
def test_round_trip(msg) -> None:
    back = decode(encode(msg))
    assert type(back) is type(msg)
    assert back == msg  # typed fields come back as the same values
    assert encode(back) == encode(msg)


def test_payload_is_plain_msgpack_any_language_can_read() -> None:
    obj = msgpack.unpackb(encode(VALID[0]), raw=False)
    assert obj["v"] == 2 and obj["kind"] == "state" and obj["sender"] == "aqua-1" and obj["seq"] == 1
    assert obj["predecessor"] == "aqua-0"
    assert obj["command"] == {"yaw_rate": 0.1, "pitch_rate": 0.0, "roll_rate": 0.0, "forward": 0.4, "vertical": 0.0}
    tel = msgpack.unpackb(encode(VALID[1]), raw=False)  # named fields all the way down, no positions
    assert tel["track"]["box"] == {"cx": 0.5, "cy": 0.5, "w": 0.2, "h": 0.1} and tel["track"]["stale_s"] == 0.3
    assert tel["errors"] == {"x": 0.0, "y": 0.0, "area": 0.1} and tel["detection"]["confidence"] == 0.9
    truth = msgpack.unpackb(encode(VALID[4]), raw=False)
    assert truth["poses"]["aqua-0"]["z"] == -5.0 and truth["boxes"][0]["range_m"] == 1.8


def _mutate(field: str, value, msg: int = 0) -> bytes:
    obj = msgpack.unpackb(encode(VALID[msg]), raw=False)
    path = field.split(".")
    node = obj
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    return msgpack.packb(obj)


@pytest.mark.parametrize(
    "payload, message",
    [
        (b"", "not msgpack"),
        (b"\x93\x01\x02\x03", "must be a msgpack map"),
        (_mutate("v", 99), "schema version 99"),
        (_mutate("kind", "teleport"), "unknown message kind"),
        (_mutate("command.forward", math.nan), "command.forward: must be finite"),
        (_mutate("command.yaw_rate", math.inf), "command.yaw_rate: must be finite"),
        (_mutate("rank", -1), "rank: must be an integer"),
        (_mutate("mode", "dancing"), "mode: must be one of"),
        (_mutate("command", [0, 0, 0, 0, 0]), "command: must be a map"),
        (_mutate("command", {"forward": 0.1}), "command: missing field 'yaw_rate'"),
        (_mutate("track.box.w", -0.1, msg=1), "track.box.w: must be finite and in"),
        (_mutate("track.stale_s", "old", msg=1), "track.stale_s: must be a number"),
        (_mutate("detection.confidence", 1.5, msg=1), "detection.confidence: must be finite and in"),
        (_mutate("errors", [0, 0, 0], msg=1), "errors: must be a map"),
        (_mutate("boxes", [{"observer": "aqua-1"}], msg=4), "missing field 'target'"),
        (_mutate("predecessor", "a/b"), "predecessor: must be a string"),
        (_mutate("sender", "*"), "sender: must be a string"),
        (_mutate("extra", 1), "unknown field 'extra'"),
        (_mutate("health", {f"k{i}": 1.0 for i in range(40)}), "at most 16 entries"),
    ],
)
def test_invalid_payloads_raise_one_error_type_naming_the_field(payload: bytes, message: str) -> None:
    with pytest.raises(WireError, match=message.replace("(", r"\(")):
        decode(payload)


def test_expected_kind_is_enforced() -> None:
    with pytest.raises(WireError, match="expected 'state', got 'cmd'"):
        decode(encode(VALID[3]), expect=State)


def test_encode_refuses_invalid_messages() -> None:
    with pytest.raises(WireError):
        encode(State(sender="aqua-1", seq=1, t=0.0, invalid_rx=-1))


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=512))
def test_random_bytes_never_crash_the_decoder(data: bytes) -> None:
    try:
        decode(data)
    except WireError:
        pass


_json_like = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=20)
    | st.binary(max_size=20),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=20,
)


@settings(max_examples=1500, deadline=None)
@given(st.sampled_from(VALID), st.data())
def test_mutated_valid_messages_never_crash_the_decoder(msg, data) -> None:
    obj = msgpack.unpackb(encode(msg), raw=False)
    key = data.draw(st.sampled_from(sorted(obj)))
    obj[key] = data.draw(_json_like)
    if data.draw(st.booleans()):
        del obj[data.draw(st.sampled_from(sorted(obj)))]
    try:
        back = decode(msgpack.packb(obj, use_bin_type=True))
    except WireError:
        return
    # Whatever the decoder accepts re-encodes: it is a valid message.
    encode(back)


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(VALID), st.data())
def test_bit_flips_never_crash_the_decoder(msg, data) -> None:
    raw = bytearray(encode(msg))
    for _ in range(data.draw(st.integers(1, 6))):
        raw[data.draw(st.integers(0, len(raw) - 1))] ^= 1 << data.draw(st.integers(0, 7))
    try:
        decode(bytes(raw))
    except WireError:
        pass


@pytest.mark.parametrize(
    "build, expected",
    [
        (lambda: keys.alive("f1", 3, "aqua-3"), "convoy/f1/alive/3/aqua-3"),
        (lambda: keys.robot_topic("f1", "aqua-3", "state"), "convoy/f1/robot/aqua-3/state"),
        (lambda: keys.all_robots("f1", "telemetry"), "convoy/f1/robot/*/telemetry"),
        (lambda: keys.truth("f1"), "convoy/f1/sim/truth"),
    ],
)
def test_keys(build, expected: str) -> None:
    assert build() == expected


@pytest.mark.parametrize("name", ["", "a/b", "*", "**", "a b", "x" * 65, "-lead"])
def test_names_that_would_break_key_expressions_are_refused(name: str) -> None:
    with pytest.raises(ValueError, match="name must be"):
        keys.alive("f1", 0, name)


def test_parse_alive() -> None:
    assert keys.parse_alive("f1", "convoy/f1/alive/3/aqua-3") == (3, "aqua-3")
    assert keys.parse_alive("f1", "convoy/f2/alive/3/aqua-3") is None
    assert keys.parse_alive("f1", "convoy/f1/alive/x/aqua-3") is None


def _nested_in(msg, field: str, depth: int) -> bytes:
    from tests.transport.hostile import with_nested_field

    return with_nested_field(msg, field, depth)


@pytest.mark.parametrize("depth", [990, 1000, 1010, 1020, 1023, 1024])
@pytest.mark.parametrize("msg", VALID, ids=lambda m: m.KIND)
def test_nesting_990_to_1024_deep_is_a_wire_error_with_a_short_message(msg, depth: int) -> None:
    for field in ("sender", "t", *sorted(msg.SPEC)):
        with pytest.raises(WireError) as err:
            decode(_nested_in(msg, field, depth))
        assert len(str(err.value)) < 400, str(err.value)[:400]


@pytest.mark.parametrize(
    "key, expected",
    [
        ("convoy/f1/alive/1/aqua-1", (1, "aqua-1")),
        ("convoy/f1/alive/0/aqua-0", (0, "aqua-0")),
        ("convoy/f1/alive/01/aqua-1", None),
        ("convoy/f1/alive/000001/aqua-1", None),
        ("convoy/f1/alive/+1/aqua-1", None),
        ("convoy/f1/alive/١/aqua-1", None),  # a non-ASCII digit
        ("convoy/f1/alive/1234567/aqua-1", None),
        ("convoy/f1/alive/1/aqua-1\n", None),
        ("convoy/f1/alive/1/" + "x" * 65, None),
    ],
)
def test_only_canonical_liveliness_keys_parse(key: str, expected) -> None:
    assert keys.parse_alive("f1", key) == expected


def test_summaries_of_hostile_values_are_bounded() -> None:
    from convoy.summary import summarize

    deep: list = []
    for _ in range(5000):
        deep = [deep]
    for value in (deep, "x" * 10_000, b"\x00" * 10_000, 10**5000, {str(i): i for i in range(1000)}, object()):
        assert len(summarize(value)) <= 60
    with pytest.raises(ValueError) as err:
        keys.check_name("robot", "x" * 10_000)
    assert len(str(err.value)) < 200


@pytest.mark.parametrize(
    "shape, ext",
    [
        ((240, 320, 3), ".jpg"),
        ((240, 320, 3), ".png"),
        ((10000, 10000), ".png"),
        ((8000, 8000), ".jpg"),
        ((7, 5), ".jpg"),
    ],
)
def test_image_size_is_read_from_the_header(shape, ext: str) -> None:
    import cv2
    import numpy as np

    from convoy.wire.images import image_size

    data = cv2.imencode(ext, np.zeros(shape, np.uint8))[1].tobytes()
    assert image_size(data) == (shape[1], shape[0])
    assert image_size(data[:20]) is None or ext == ".png"  # truncated before the frame header (JPEG)
    assert image_size(b"GIF89a" + data) is None and image_size(b"") is None
