"""Bad camera frames over Zenoh: the agent keeps running, counts them, never commands NaN or past limits."""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
import pytest

from convoy.config import load_robot
from convoy.transport import NetworkOptions, open_session
from convoy.wire import CameraFrame, CommandMsg, State, Telemetry, decode, encode, keys
from tests.conftest import ROOT, Processes, wait_until

pytestmark = pytest.mark.zenoh


def test_corrupt_and_wrong_size_frames_are_counted_and_commands_stay_sane(procs: Processes, fleet: str) -> None:
    import zenoh

    cfg = ROOT / "robots" / "aqua-1.toml"
    body = load_robot(cfg).body
    good = cv2.imencode(".jpg", np.full((240, 320, 3), 80, np.uint8))[1].tobytes()
    small = cv2.imencode(".jpg", np.full((120, 160, 3), 80, np.uint8))[1].tobytes()
    with open_session(NetworkOptions(fleet=fleet)) as s:
        tele = s.declare_subscriber(keys.robot_topic(fleet, "aqua-1", "telemetry"), zenoh.handlers.FifoChannel(4096))
        cmds = s.declare_subscriber(keys.robot_topic(fleet, "aqua-1", "cmd"), zenoh.handlers.FifoChannel(4096))
        states = s.declare_subscriber(keys.robot_topic(fleet, "aqua-1", "state"), zenoh.handlers.RingChannel(8))
        cam = s.declare_publisher(keys.robot_topic(fleet, "aqua-1", "camera"))
        token = s.liveliness().declare_token(keys.alive(fleet, 0, "aqua-0"))  # someone ahead: it follows
        procs.start("aqua-1", "agent", "--config", str(cfg), "--fleet", fleet, "--set", "detector.name=mdpm")

        def following_and_ready() -> bool:
            m = states.try_recv()
            st = decode(m.payload.to_bytes(), expect=State) if m is not None else None
            return st is not None and st.predecessor == "aqua-0" and st.health.get("perception_ready") == 1.0

        wait_until(following_and_ready, 30.0, "aqua-1 following aqua-0 with its pipeline built")
        kinds = [
            ("good", good),
            ("corrupt", good[: len(good) // 3] + b"\x00" * 50),
            ("garbage", b"\xff\xd8junk"),
            ("small", small),
        ]
        for i in range(120):
            name, data = kinds[i % len(kinds)]
            cam.put(
                encode(
                    CameraFrame(
                        sender="world", seq=i + 1, t=time.time(), encoding="jpeg", width=320, height=240, data=data
                    )
                )
            )
            time.sleep(1 / 30)  # a 30 fps camera
        tel, commands = [], []

        def all_counted() -> bool:
            while (m := tele.try_recv()) is not None:
                tel.append(decode(m.payload.to_bytes(), expect=Telemetry))
            while (m := cmds.try_recv()) is not None:
                commands.append(decode(m.payload.to_bytes(), expect=CommandMsg))
            last = tel[-1].counters if tel else {}
            return last.get("corrupt_frame", 0) >= 20 and last.get("wrong_size", 0) >= 10

        wait_until(all_counted, 10.0, "the bad frames counted in aqua-1's telemetry")
        for e in (tele, cmds, states, cam, token):
            e.undeclare()
    assert procs.procs["aqua-1"].poll() is None, procs.log("aqua-1")
    assert len(tel) >= 60, procs.log("aqua-1")
    last = tel[-1].counters
    assert last.get("corrupt_frame", 0) >= 20 and last.get("wrong_size", 0) >= 10, last
    limits = (body.max_yaw_rate, body.max_pitch_rate, body.max_roll_rate, body.max_forward, body.max_vertical)
    for c in commands:
        assert all(math.isfinite(v) for v in c.command.as_tuple())
        assert all(abs(v) <= lim + 1e-9 for v, lim in zip(c.command.as_tuple(), limits)), c.command
    assert procs.stop("aqua-1") == 0
