"""An agent fed from a video file (OpenCV) instead of the camera key: frames reach its pipeline."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from convoy.transport import NetworkOptions, open_session
from convoy.wire import Telemetry, decode, keys
from tests.conftest import ROOT, Processes

pytestmark = pytest.mark.zenoh


def _video(path, frames: int = 45) -> None:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15, (320, 240))
    rng = np.random.default_rng(0)
    for i in range(frames):
        img = np.full((240, 320, 3), (90, 70, 20), np.uint8)
        cv2.rectangle(img, (140 + int(20 * np.sin(i / 3)), 100), (190, 140), (0, 200, 230), -1)
        w.write(np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8))
    w.release()


def test_agent_reads_a_video_file(procs: Processes, fleet: str, tmp_path) -> None:
    import zenoh

    clip = tmp_path / "clip.avi"
    _video(clip)
    with open_session(NetworkOptions(fleet=fleet)) as s:
        sub = s.declare_subscriber(keys.robot_topic(fleet, "aqua-1", "telemetry"), zenoh.handlers.FifoChannel(1024))
        procs.start(
            "aqua-1",
            "agent",
            "--config",
            str(ROOT / "robots" / "aqua-1.toml"),
            "--fleet",
            fleet,
            "--camera",
            f"video:{clip}",
            "--set",
            "detector.name=mdpm",
        )
        got: list[Telemetry] = []
        deadline = time.monotonic() + 20
        while len(got) < 30 and time.monotonic() < deadline:
            if (m := sub.try_recv()) is not None:
                got.append(decode(m.payload.to_bytes(), expect=Telemetry))
            else:
                time.sleep(0.01)
        sub.undeclare()
    assert len(got) >= 30, procs.log("aqua-1")
    stamps = [g.frame_stamp for g in got]
    assert stamps == sorted(stamps)
    span = stamps[-1] - stamps[0]
    assert 1.5 < span < 3.0, f"30 frames of a 15 fps clip span {span:.2f} s (paced at the file's rate)"
    assert all(g.mode == "orphaned" for g in got)  # nobody ahead: it holds still whatever it sees
    assert all(g.command.is_zero() for g in got)
    assert procs.stop("aqua-1") == 0


def test_bad_camera_source_exits_2(tmp_path) -> None:
    from tests.conftest import run_convoy

    out = run_convoy(
        "agent", "--config", str(ROOT / "robots" / "aqua-1.toml"), "--fleet", "x", "--camera", "webcam", timeout=30
    )
    assert out.returncode == 2 and "--camera must be zenoh, video:PATH or device:N" in out.stderr
    out = run_convoy(
        "agent",
        "--config",
        str(ROOT / "robots" / "aqua-1.toml"),
        "--fleet",
        "x",
        "--camera",
        f"video:{tmp_path}/none.avi",
        timeout=30,
    )
    assert out.returncode == 2 and "cannot open it" in out.stderr
