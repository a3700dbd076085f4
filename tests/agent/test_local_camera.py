"""The local camera (``convoy agent --camera video:…``): a paced video's frames carry its own timeline."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from convoy.agent.camera import LocalCamera


def test_a_paced_video_stamps_frames_on_its_own_timeline_even_when_reading_is_slow(tmp_path) -> None:
    cv2 = pytest.importorskip("cv2")
    clip = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (64, 48))
    for k in range(10):
        writer.write(np.full((48, 64, 3), 20 * k, np.uint8))
    writer.release()
    ticks = itertools.count()
    # Each reading of the clock is 0.1 s after the last: a reader slower than the video's 15 fps,
    # so the camera never waits and frames are decoded back to back.
    cam = LocalCamera("video", str(clip), clock=lambda: next(ticks) * 0.1)
    stamps: list[float] = []
    cam.notify = lambda: stamps.append(cam.latest()[1])
    cam.start()
    assert cam.ended.wait(5.0)
    cam.close()
    assert stamps == pytest.approx([k / 15 for k in range(10)])
