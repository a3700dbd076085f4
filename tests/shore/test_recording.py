"""MCAP recordings without a network: what the writer puts in the file, what the reader gets back,
recovery of a cut file, the errors at start, and the report's summary against the demo's recorder."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from convoy.settings import ConfigError
from convoy.shore.recorder import ConvoyRecorder
from convoy.shore.recording import McapSink, read_recording
from convoy.shore.replay import rename
from convoy.shore.report import report
from convoy.types import Box, Detection, ServoErrors, Track
from convoy.wire import BodyPose, CameraFrame, State, Telemetry, TruthBox, WorldTruth, decode, encode, keys

FLEET = "rec"
JPEG = bytes.fromhex(
    "ffd8ffe000104a46494600010100000100010000ffc00011080010002003012200021101031101ffd9"
)  # 32×16 header


def protobuf(schema, data: bytes):
    """Decode ``data`` with a Foxglove schema (a protobuf FileDescriptorSet), as Foxglove does."""
    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name)).FromString(data)


def fleet_run(seconds: float = 6.0, rate: float = 10.0, skip: frozenset[int] = frozenset()):
    """A little convoy a0 ← a1 as the station would hear it: (kind, key or None, payload or alive, log ns)."""
    t0 = 1_700_000_000.0
    out = [("alive", keys.alive(FLEET, rank, robot), True, round(t0 * 1e9)) for rank, robot in enumerate(("a0", "a1"))]
    for i in range(int(seconds * rate)):
        t = t0 + i / rate
        log = round((t + 0.004) * 1e9)
        poses = {
            "a0": BodyPose(2.0 + 0.05 * i, 0.0, -3.0, 0.0, 0.0, 0.1),
            "a1": BodyPose(0.05 * i, 0.0, -3.0, 0.0, 0.0, 0.0),
        }
        truth_box = Box(0.5, 0.5, 0.3, 0.2)
        visible = not 20 <= i < 24
        out.append(
            (
                "sample",
                keys.truth(FLEET),
                encode(
                    WorldTruth(
                        sender="world",
                        seq=i + 1,
                        t=t,
                        poses=poses,
                        observers=("a1",),
                        boxes=(TruthBox("a1", "a0", truth_box, 1.0, 2.0),) if visible else (),
                    )
                ),
                log,
            )
        )
        out.append(
            (
                "sample",
                keys.robot_topic(FLEET, "a1", "camera"),
                encode(CameraFrame(sender="world", seq=i + 1, t=t, encoding="jpeg", width=32, height=16, data=JPEG)),
                log,
            )
        )
        track = Track(Box(0.52, 0.5, 0.3, 0.2), (0.0, 0.0, 0.0, 0.0), 0.0, 0.01, 1, 0.9, i / rate) if visible else None
        if i not in skip:  # a telemetry seq the recorder never heard
            out.append(
                (
                    "sample",
                    keys.robot_topic(FLEET, "a1", "telemetry"),
                    encode(
                        Telemetry(
                            sender="a1",
                            seq=i + 1,
                            t=t + 0.01,
                            mode="following",
                            frame_stamp=t,
                            detection=Detection(track.box, 0.9) if track else None,
                            track=track,
                            errors=ServoErrors(0.0, 0.0, 0.05),
                        )
                    ),
                    log + 10_000_000,
                )
            )
        for robot, rank, pred in (("a0", 0, None), ("a1", 1, "a0")):
            out.append(
                (
                    "sample",
                    keys.robot_topic(FLEET, robot, "state"),
                    encode(
                        State(
                            sender=robot,
                            seq=i + 1,
                            t=t,
                            rank=rank,
                            role="leader" if rank == 0 else "follower",
                            mode="leading" if rank == 0 else "following",
                            predecessor=pred,
                        )
                    ),
                    log + 20_000_000,
                )
            )
    return out


def record(path: Path, run) -> McapSink:
    sink = McapSink(path, FLEET)
    for kind, key, value, log in run:
        if kind == "alive":
            sink.on_alive(key, value, log)
        else:
            sink.on_sample(key, value, log)
    sink.on_chain(["a0", "a1"], run[-1][3])
    sink.close()
    return sink


def test_raw_channels_hold_the_payloads_byte_exact_with_seq_and_times(tmp_path: Path) -> None:
    run = fleet_run()
    record(tmp_path / "r.mcap", run)
    with open(tmp_path / "r.mcap", "rb") as f:
        reader = make_reader(f)
        raw = [
            (c.topic, c.message_encoding, c.schema_id, dict(c.metadata), m.log_time, m.publish_time, m.sequence, m.data)
            for _s, c, m in reader.iter_messages(log_time_order=False)
            if c.message_encoding == "msgpack"
        ]
        summary = reader.get_summary()
    sent = [(key, value, log) for kind, key, value, log in run if kind == "sample"]
    got = [(topic, data, log) for topic, _e, _s, meta, log, _p, _q, data in raw if "kind" in meta]
    assert got == sent
    state = next(r for r in raw if r[0].endswith("a1/state") and r[6] == 3)
    assert state[3] == {"convoy.wire.version": "2", "kind": "state"}
    assert state[2] == 0 and state[5] == round((1_700_000_000.0 + 0.2) * 1e9)
    assert summary is not None and len(summary.chunk_indexes) >= 1
    assert {c.topic for c in summary.channels.values()} >= {
        "/a1/camera",
        "/a1/camera/annotations",
        "/tf",
        "/scene",
        "/chain",
    }


def test_metadata_counts_messages_and_seq_gaps_per_channel(tmp_path: Path) -> None:
    record(tmp_path / "r.mcap", fleet_run(skip=frozenset({5, 6, 30})))
    rec = read_recording(tmp_path / "r.mcap")
    counts = rec.counts()
    assert counts[keys.robot_topic(FLEET, "a1", "telemetry")] == {
        "messages": 57,
        "first_seq": 1,
        "last_seq": 60,
        "missing": 3,
        "out_of_order": 0,
        "invalid": 0,
    }
    assert counts[keys.truth(FLEET)]["messages"] == 60 and counts[keys.truth(FLEET)]["missing"] == 0
    assert rec.metadata["convoy.recording"]["missing"] == "3" and rec.complete


def test_viewable_channels_decode_with_their_foxglove_schemas(tmp_path: Path) -> None:
    record(tmp_path / "r.mcap", fleet_run())
    seen: dict[str, object] = {}
    with open(tmp_path / "r.mcap", "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == "protobuf":
                assert schema.encoding == "protobuf" and schema.name.startswith("foxglove.")
                seen.setdefault(channel.topic, protobuf(schema, message.data))
    image, notes, tf, scene, chain = (
        seen[t] for t in ("/a1/camera", "/a1/camera/annotations", "/tf", "/scene", "/chain")
    )
    assert image.format == "jpeg" and image.data == JPEG and image.frame_id == "a1/camera"
    assert len(notes.points) == 2 and len(notes.points[0].points) == 4  # detection and track, as box outlines
    assert math.isclose(notes.points[1].points[0].x, (0.52 - 0.15) * 32, abs_tol=1e-6)
    assert [t.child_frame_id for t in tf.transforms] == ["a0", "a1"] and tf.transforms[0].translation.x == 2.0
    assert math.isclose(tf.transforms[0].rotation.z, math.sin(0.05), abs_tol=1e-9)
    assert [e.id for e in scene.entities] == ["a0", "a1"] and len(scene.entities[0].cubes) == 1
    assert chain.message == "chain: a0 <- a1"


def test_a_file_cut_mid_write_is_recovered_up_to_its_last_whole_chunk(tmp_path: Path) -> None:
    run = fleet_run(seconds=40.0)  # several chunks
    record(tmp_path / "full.mcap", run)
    data = (tmp_path / "full.mcap").read_bytes()
    full = read_recording(tmp_path / "full.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.8)])
    rec = read_recording(cut)
    assert not rec.complete and "recovered" in rec.describe()
    assert 0.6 * full.seconds < rec.seconds < full.seconds
    assert rec.messages == full.messages[: len(rec.messages)]  # a prefix, in order, byte-exact


@pytest.mark.parametrize(
    "content, what",
    [
        (b"", "not an MCAP file"),
        (b"hello, this is a text file\n", "not an MCAP file"),
        (b"\x89MCAP0\r\n\x01\x05", "cut inside its header"),
        (b"\x89MCAP0\r", "not an MCAP file"),
    ],
)
def test_a_file_that_is_not_mcap_is_one_clear_error(tmp_path: Path, content: bytes, what: str) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(ConfigError, match=what) as err:
        read_recording(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "where, what",
    [
        ("missing/dir/r.mcap", "No such file or directory"),
        (".", "Is a directory"),
        ("/dev/full", "No space left on device"),
    ],
)
def test_an_unwritable_path_or_a_full_disk_is_an_error_at_start(tmp_path: Path, where: str, what: str) -> None:
    path = Path(where) if where.startswith("/") else tmp_path / where
    if not path.parent.exists() and where.startswith("/"):
        pytest.skip(f"{path.parent} does not exist here")
    with pytest.raises(ConfigError, match=what):
        McapSink(path, FLEET)


def test_the_report_summary_is_the_demo_recorders_and_the_plots_are_written(tmp_path: Path) -> None:
    run = fleet_run(seconds=8.0)
    record(tmp_path / "r.mcap", run)
    demo = ConvoyRecorder(["a0", "a1"])  # what the demo's station joins, fed the same messages
    for kind, key, value, _log in run:
        if kind == "sample" and key == keys.truth(FLEET):
            demo.on_truth(decode(value))
        elif kind == "sample" and key.endswith("/telemetry"):
            demo.on_telemetry(decode(value))
    demo.trim(3.0)
    result = report(read_recording(tmp_path / "r.mcap"), tmp_path / "out")
    assert result["followers"] == demo.summary()
    assert result["followers"][0]["tracks"] == 1 and result["chain"] == ["a0", "a1"]
    for name in ("trajectories", "distance", "modes", "track_lengths"):
        png = tmp_path / "out" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["followers"] == demo.summary()


@pytest.mark.parametrize(
    "key, fleet, renamed",
    [
        ("convoy/a/robot/r1/state", "b", "convoy/b/robot/r1/state"),
        ("convoy/a/alive/0/r0", "b-2", "convoy/b-2/alive/0/r0"),
        ("convoy/a/sim/truth", None, "convoy/a/sim/truth"),
    ],
)
def test_replay_renames_the_fleet_chunk_only(key: str, fleet: str | None, renamed: str) -> None:
    assert rename(key, fleet) == renamed
