"""`convoy world` on the network: frames at the camera rate, commands applied, truth published."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from convoy.transport import NetworkOptions, open_session
from convoy.types import Command
from convoy.wire import CameraFrame, CommandMsg, WorldTruth, decode, encode, keys
from tests.conftest import ROOT, Processes, wait_until

pytestmark = pytest.mark.zenoh


def test_world_streams_frames_applies_commands_and_publishes_truth(procs: Processes, fleet: str) -> None:
    import zenoh

    procs.start("world", "world", "--topology", str(ROOT / "topology" / "demo.toml"), "--fleet", fleet)
    with open_session(NetworkOptions(fleet=fleet)) as s:
        cam = s.declare_subscriber(keys.robot_topic(fleet, "aqua-1", "camera"), zenoh.handlers.FifoChannel(1024))
        truth = s.declare_subscriber(keys.truth(fleet), zenoh.handlers.FifoChannel(4096))
        cmd = s.declare_publisher(keys.robot_topic(fleet, "aqua-0", "cmd"))
        junk = s.declare_publisher(keys.robot_topic(fleet, "aqua-2", "cmd"))
        wait_until(lambda: cam.try_recv() is not None or procs.procs["world"].poll() is not None, 20.0, "a frame")
        assert procs.procs["world"].poll() is None, procs.log("world")
        while truth.try_recv() is not None:
            pass
        while cam.try_recv() is not None:
            pass
        t0 = time.monotonic()
        seq = 0
        while time.monotonic() - t0 < 3.0:
            seq += 1
            cmd.put(
                encode(
                    CommandMsg(sender="aqua-0", seq=seq, t=time.time(), command=Command(forward=0.8), mode="leading")
                )
            )
            junk.put(b"\x00not a command")
            time.sleep(0.1)
        frames = []
        while (m := cam.try_recv()) is not None:
            frames.append(decode(m.payload.to_bytes(), expect=CameraFrame))
        truths = []
        while (m := truth.try_recv()) is not None:
            truths.append(decode(m.payload.to_bytes(), expect=WorldTruth))
        for e in (cam, truth, cmd, junk):
            e.undeclare()
    assert 35 <= len(frames) <= 55, f"{len(frames)} frames in 3 s at 15 Hz"
    img = cv2.imdecode(np.frombuffer(frames[-1].data, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (240, 320, 3) and frames[-1].width == 320
    x0, x1 = truths[0].poses["aqua-0"].x, truths[-1].poses["aqua-0"].x
    assert x1 - x0 > 0.8, f"the leader commanded forward moved {x1 - x0:.2f} m in 3 s"
    assert abs(truths[-1].poses["aqua-2"].x - truths[0].poses["aqua-2"].x) < 0.2  # junk commands ignored
    assert any(b.observer == "aqua-1" and b.target == "aqua-0" for b in truths[-1].boxes)
    assert procs.procs["world"].poll() is None
    assert procs.stop("world") == 0
    assert "dropping invalid command" in procs.log("world")
