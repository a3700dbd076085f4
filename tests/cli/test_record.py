"""convoy record / replay / report and the live Foxglove view, with real processes on loopback."""

from __future__ import annotations

import asyncio
import base64
import json
import signal
import struct
import time
from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from convoy.shore.recording import read_recording
from convoy.transport import NetworkOptions, open_session
from convoy.wire import keys
from tests.conftest import ROOT, Processes, run_convoy, wait_until

DEMO = str(ROOT / "topology" / "demo.toml")
CAMERAS = ("aqua-0", "aqua-1", "aqua-2")


def started(procs: Processes, name: str, text: str = "→", timeout: float = 20.0) -> None:
    wait_until(lambda: text in procs.log(name), timeout, f"{name} to start")


def frames_recorded(path: Path) -> int:
    try:
        return sum(1 for m in read_recording(path).messages if m[0].endswith("/camera"))
    except Exception:
        return 0


def last_json(log: str) -> dict:
    return json.loads(next(line for line in reversed(log.splitlines()) if line.startswith("{")))


@pytest.mark.zenoh
def test_record_then_replay_into_a_second_recorder_gives_the_same_messages(
    procs: Processes, fleet: str, tmp_path: Path
) -> None:
    first, second = tmp_path / "first.mcap", tmp_path / "second.mcap"
    procs.start("rec", "record", "--fleet", fleet, "--out", str(first), "--format", "json")
    started(procs, "rec")
    procs.start("world", "world", "--topology", DEMO, "--fleet", fleet)
    with open_session(NetworkOptions(fleet=fleet)) as session:
        token = session.liveliness().declare_token(keys.alive(fleet, 0, "aqua-0"))
        wait_until(lambda: frames_recorded(first) > 0, 20, "the world's first frames on disk", interval=0.2)
        time.sleep(2.0)  # record a few seconds of the world
        token.undeclare()
        time.sleep(0.3)
    assert procs.stop("world") == 0
    assert procs.stop("rec") == 0
    summary = last_json(procs.log("rec"))
    cams = {k: v for k, v in summary["channels"].items() if k.endswith("/camera")}
    assert set(cams) == {keys.robot_topic(fleet, r, "camera") for r in CAMERAS}
    for c in cams.values():  # from the world's first frame: nothing lost, nothing missing
        assert c["first_seq"] == 1 and c["missing"] == 0 and c["messages"] == c["last_seq"] > 20
    rec = read_recording(first)
    assert rec.complete and rec.counts() == summary["channels"]

    other = f"{fleet}r"
    procs.start("rec2", "record", "--fleet", other, "--out", str(second), "--format", "json")
    started(procs, "rec2")
    out = run_convoy("replay", str(first), "--fleet", other, "--rate", "2", timeout=60)
    assert out.returncode == 0, out.stderr
    assert "complete" in out.stderr and json.loads(out.stdout)["messages"] == sum(
        c["messages"] for k, c in rec.counts().items() if "/alive/" not in k
    )
    time.sleep(0.5)
    assert procs.stop("rec2") == 0
    again = read_recording(second)

    def raw(r, fl):  # per key (fleet name taken out): the payloads in order
        out: dict[str, list] = {}
        for topic, _meta, _log, _seq, data in r.messages:
            out.setdefault(topic.replace(f"convoy/{fl}/", ""), []).append(data)
        return out

    assert raw(again, other) == raw(rec, fleet)  # every payload, byte for byte, in order, tokens included
    assert set(again.views) == set(rec.views) >= {"/aqua-1/camera", "/tf", "/scene"}


@pytest.mark.zenoh
@pytest.mark.parametrize("seconds, recovered", [(4.0, 3.0), pytest.param(20.0, 19.0, marks=pytest.mark.slow)])
# recovered: all but the chunk being filled (~0.15 s) and the world's frames not yet flushed at the kill
def test_a_killed_recorder_leaves_a_file_that_replay_and_report_recover(
    procs: Processes, fleet: str, tmp_path: Path, seconds: float, recovered: float
) -> None:
    path = tmp_path / "killed.mcap"
    procs.start("world", "world", "--topology", DEMO, "--fleet", fleet)
    time.sleep(3.0)  # the world renders before the recorder starts: the recorder's 20 s are all data
    procs.start("rec", "record", "--fleet", fleet, "--out", str(path))
    started(procs, "rec")  # listening (on a loaded machine a Python process takes a while to get there)
    time.sleep(seconds)
    procs.procs["rec"].send_signal(signal.SIGKILL)
    procs.procs["rec"].wait(10)
    out = run_convoy("report", str(path), "--out", str(tmp_path / "report"), timeout=60)
    assert out.returncode == 0, out.stderr
    assert "recovered" in out.stderr, out.stderr
    result = json.loads(out.stdout)
    assert not result["complete"] and result["recovered_s"] >= recovered
    assert (tmp_path / "report" / "trajectories.png").stat().st_size > 5000
    out = run_convoy("replay", str(path), "--rate", "8", "--fleet", f"{fleet}x", timeout=60)
    assert out.returncode == 0 and "recovered" in out.stderr, out.stderr
    assert json.loads(out.stdout)["recovered_s"] == result["recovered_s"]


@pytest.mark.parametrize("content", [b"not a recording\n", b"\x89MCAP0\r\n\x01"])
@pytest.mark.parametrize("command", ["report", "replay"])
def test_a_file_that_is_not_mcap_or_cut_in_its_header_is_one_line_and_exit_2(
    tmp_path: Path, command: str, content: bytes
) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    out = run_convoy(command, str(path), *(["--out", str(tmp_path / "o")] if command == "report" else []), timeout=30)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and str(path) in out.stderr, out.stderr


@pytest.mark.parametrize("where", ["/dev/full", "{tmp}/no/such/dir/r.mcap", "{tmp}"])
def test_record_to_an_unwritable_path_or_full_disk_fails_at_start(tmp_path: Path, fleet: str, where: str) -> None:
    target = where.format(tmp=tmp_path)
    t0 = time.monotonic()
    out = run_convoy("record", "--fleet", fleet, "--out", target, "--duration", "30", timeout=30)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and target in out.stderr, out.stderr
    assert time.monotonic() - t0 < 10


def _protobuf(name: str, schema_b64: str, data: bytes):
    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64)).file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name)).FromString(data)


async def _foxglove_client(port: int, want: set[str], timeout: float) -> tuple[dict, dict]:
    """A plain WebSocket client speaking the Foxglove protocol: subscribe to every channel, keep one message each."""
    import websockets

    channels: dict[int, dict] = {}
    first: dict[str, object] = {}
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not want <= set(first):
            try:
                msg = await asyncio.wait_for(ws.recv(), 1.0)
            except TimeoutError:
                continue
            if isinstance(msg, str):
                op = json.loads(msg)
                if op["op"] == "advertise":
                    new = [c for c in op["channels"] if c["id"] not in channels]
                    channels.update({c["id"]: c for c in new})
                    await ws.send(
                        json.dumps(
                            {"op": "subscribe", "subscriptions": [{"id": c["id"], "channelId": c["id"]} for c in new]}
                        )
                    )
            elif msg[0] == 1:  # message data: opcode, subscription id, log time, payload
                sub, _log_time = struct.unpack_from("<IQ", msg, 1)
                c = channels[sub]
                first.setdefault(c["topic"], _protobuf(c["schemaName"], c["schema"], msg[13:]))
    return {c["topic"]: c for c in channels.values()}, first


@pytest.mark.zenoh
def test_a_foxglove_client_receives_camera_and_pose_messages_from_the_shore(procs: Processes, fleet: str) -> None:
    procs.start("world", "world", "--topology", DEMO, "--fleet", fleet)
    procs.start("shore", "shore", "--fleet", fleet, "--foxglove", "--port", "0", "--format", "json")
    started(procs, "shore", "ws://127.0.0.1:")
    port = int(procs.log("shore").split("ws://127.0.0.1:")[1].split()[0])
    want = {"/aqua-1/camera", "/tf", "/scene"}
    channels, first = asyncio.run(_foxglove_client(port, want, timeout=30))
    assert want <= set(first), (sorted(channels), sorted(first))
    assert channels["/aqua-1/camera"]["schemaName"] == "foxglove.CompressedImage"
    image = first["/aqua-1/camera"]
    assert image.format == "jpeg" and image.data[:2] == b"\xff\xd8" and image.frame_id == "aqua-1/camera"
    assert {t.child_frame_id for t in first["/tf"].transforms} == set(CAMERAS)
    assert {e.id for e in first["/scene"].entities} == set(CAMERAS)
    assert procs.stop("shore") == 0


@pytest.mark.zenoh
def test_replay_loop_starts_again_until_stopped(procs: Processes, fleet: str, tmp_path: Path) -> None:
    from tests.shore.test_recording import FLEET, fleet_run, record

    path = tmp_path / "short.mcap"
    record(path, fleet_run(seconds=1.0))
    one_loop = sum(1 for m in read_recording(path).messages if "/alive/" not in m[0])
    heard: list[str] = []
    with open_session(NetworkOptions(fleet=fleet)) as session:
        sub = session.declare_subscriber(f"convoy/{fleet}/**", lambda s: heard.append(str(s.key_expr)))
        procs.start("replay", "replay", str(path), "--fleet", fleet, "--rate", "4", "--loop")
        wait_until(lambda: len(heard) > 2 * one_loop, 30, "two loops")
        assert procs.stop("replay") == 0
        sub.undeclare()
    assert all(k.startswith(f"convoy/{fleet}/") for k in heard) and FLEET not in {k.split("/")[1] for k in heard}
    assert json.loads(procs.log("replay").splitlines()[-1])["loops"] >= 2


@pytest.mark.slow
@pytest.mark.zenoh
def test_a_recorded_60_s_demo_has_every_message_and_its_report_is_the_demo_summary(tmp_path: Path) -> None:
    path = tmp_path / "demo.mcap"
    out = run_convoy(
        "demo", "--duration", "60", "--no-dashboard", "--format", "json", "--record", str(path), timeout=180
    )
    assert out.returncode == 0, out.stderr
    demo = json.loads(out.stdout)
    rec = read_recording(path)
    for key, c in rec.counts().items():  # every publisher's messages, seq 1 to its last, none missing
        assert c["first_seq"] == 1 and c["messages"] == c["last_seq"] and c["missing"] == 0, (key, c)
    world_frames = int(
        next(line for line in (Path(demo["logs"]) / "world.log").read_text().splitlines() if "world stopped" in line)
        .split(" frames")[0]
        .rsplit(" ", 1)[1]
    )
    assert world_frames == sum(c["messages"] for k, c in rec.counts().items() if k.endswith("/camera"))
    report = run_convoy("report", str(path), "--out", str(tmp_path / "report"), timeout=120)
    assert report.returncode == 0, report.stderr
    assert json.loads(report.stdout)["followers"] == demo["followers"]
