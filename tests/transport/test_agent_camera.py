"""An agent fed from a video file (OpenCV) instead of the camera key: alone, it sees, tracks and follows."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from convoy.agent.lockstep import Lockstep
from convoy.config import load_topology
from convoy.sim.geometry import CameraPose
from convoy.sim.renderer import Renderer
from convoy.sim.settings import CameraSettings
from convoy.sim.water import Water
from convoy.transport import NetworkOptions, open_session
from convoy.wire import Telemetry, decode, keys
from tests.conftest import ROOT, Processes

pytestmark = pytest.mark.zenoh


WEIGHTS = ROOT / "robots" / "weights" / "reduced_yolo.pt"
FPS = 15
SEEN_S, EMPTY_S = 4.0, 3.5  # the robot ahead in view, then open water with nobody ahead


def _rendered_video(path) -> None:
    """aqua-1's camera in the demo's water following aqua-0 for SEEN_S (the renderer, the oracle convoy),
    then open water with nobody ahead for EMPTY_S: MJPG at 15 fps."""
    topology = load_topology(ROOT / "topology" / "demo.toml")
    run = Lockstep.from_topology(topology, detector="oracle")
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (320, 240))
    visible = []
    for _ in range(round(SEEN_S * FPS)):
        view = next(f for f in run.step() if f.robot == "aqua-1")
        visible.append(view.truth is not None)
        writer.write(view.view.image)
    # Then it swims on into open water with nobody ahead (a robot-free view of the same water).
    empty = Renderer(CameraSettings(), Water.of_type(topology.simulation.water), background="open", seed=2)
    rng = np.random.default_rng(2)
    for k in range(round(EMPTY_S * FPS)):
        shot = empty.render(CameraPose.looking([0.4 * k / FPS, 0.0, -5.0], yaw=0.0), [], SEEN_S + k / FPS, rng)
        writer.write(shot.image)
    writer.release()
    assert all(visible)


@pytest.mark.skipif(not WEIGHTS.exists(), reason="the shipped ReducedYOLO weights are not in robots/weights/")
def test_an_agent_alone_on_a_rendered_video_detects_tracks_and_follows_by_sight(
    procs: Processes, fleet: str, tmp_path
) -> None:
    # No world, no other robot, no shore: only this test's subscriber to the agent's telemetry. It is
    # an advanced subscriber that fetches the agent's cache when it discovers it: the agent may start
    # its camera before the two sessions have linked, and the telemetry of those first frames is
    # then in the cache only (as a shore started late would find it).
    import zenoh
    from zenoh import ext

    clip = tmp_path / "clip.avi"
    _rendered_video(clip)
    with open_session(NetworkOptions(fleet=fleet)) as s:
        sub = ext.declare_advanced_subscriber(
            s,
            keys.robot_topic(fleet, "aqua-1", "telemetry"),
            zenoh.handlers.FifoChannel(4096),
            history=ext.HistoryConfig(detect_late_publishers=True),
            recovery=ext.RecoveryConfig(heartbeat=True),
            subscriber_detection=True,
        )
        procs.start(
            "aqua-1",
            "agent",
            "--config",
            str(ROOT / "robots" / "aqua-1.toml"),
            "--fleet",
            fleet,
            "--camera",
            f"video:{clip}",
        )
        got: list[Telemetry] = []
        deadline = time.monotonic() + 90
        quiet_since = time.monotonic()
        while time.monotonic() < deadline and not (got and time.monotonic() - quiet_since > 2.0):
            if (m := sub.try_recv()) is not None:
                got.append(decode(m.payload.to_bytes(), expect=Telemetry))
                quiet_since = time.monotonic()
            else:
                time.sleep(0.01)
        sub.undeclare()
    assert procs.procs["aqua-1"].poll() is None, procs.log("aqua-1")
    assert procs.stop("aqua-1") == 0
    assert len(got) >= 0.9 * (SEEN_S + EMPTY_S) * FPS, (len(got), procs.log("aqua-1")[-2000:])
    t0 = got[0].frame_stamp  # the camera starts with the pipeline ready: the first telemetry is frame 0
    stamps = [g.frame_stamp - t0 for g in got]
    assert stamps == sorted(stamps) and stamps[-1] == pytest.approx(SEEN_S + EMPTY_S - 1 / FPS, abs=0.3)
    seen = [g for g, t in zip(got, stamps) if 0.3 <= t <= SEEN_S - 0.2]
    gone = [g for g, t in zip(got, stamps) if t >= SEEN_S + 2.5]  # the track ends 2 s after the last box
    detected = sum(g.detection is not None for g in seen) / len(seen)
    tracked = sum(g.track is not None for g in seen) / len(seen)
    by_sight = sum(g.mode == "following-by-sight" for g in seen) / len(seen)
    print(
        f"robot in view: detection {detected:.0%}, track {tracked:.0%}, following-by-sight {by_sight:.0%} of {len(seen)}"
    )
    assert detected >= 0.9 and tracked >= 0.95 and by_sight >= 0.95
    assert sum(not g.command.is_zero() for g in seen) >= 0.9 * len(seen)  # it servos: a real command
    assert gone and all(g.track is None and g.mode == "orphaned" and g.command.is_zero() for g in gone)
    assert sum(g.detection is not None for g in gone) <= 0.1 * len(gone)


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
