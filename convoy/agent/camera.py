"""Local camera sources for an agent: a video file or a camera device through OpenCV.

On the network the camera comes from the world (or a hardware driver) on ``robot/<id>/camera``;
``convoy agent --camera video:clip.mp4`` or ``--camera device:0`` reads frames here instead. A
reader thread keeps only the newest frame (a robot acts on what it sees now, not on a backlog);
a video file is paced at its own frame rate so the pipeline sees real time steps.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from convoy.settings import ConfigError


def parse_source(text: str) -> tuple[str, str | int]:
    """``zenoh``, ``video:PATH`` or ``device:N`` → (kind, argument)."""
    if text == "zenoh":
        return "zenoh", ""
    kind, _, arg = text.partition(":")
    if kind == "video" and arg:
        return "video", arg
    if kind == "device" and arg.isdigit():
        return "device", int(arg)
    raise ConfigError(f"--camera must be zenoh, video:PATH or device:N, got {text!r}")


class LocalCamera:
    """Reads frames in a thread once :meth:`start`-ed; :meth:`latest` returns the newest (image, stamp)
    once, then None. Opening checks the source (a ConfigError if OpenCV cannot open it)."""

    def __init__(self, kind: str, arg: str | int, clock: Callable[[], float] = time.monotonic) -> None:
        import cv2

        self._cap = cv2.VideoCapture(arg)
        if not self._cap.isOpened():
            raise ConfigError(f"--camera {kind}:{arg}: cannot open it with OpenCV")
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.period = 1.0 / fps if kind == "video" and fps and fps > 0 else 0.0
        self._clock = clock
        self._lock = threading.Lock()
        self._frame: tuple[np.ndarray, float] | None = None
        self.notify: Callable[[], None] | None = None  # called after each new frame (wakes a node)
        self.ended = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="camera", daemon=True)

    @property
    def started(self) -> bool:
        return self._thread.ident is not None

    def start(self) -> None:
        """Begin reading (a video from its first frame, paced at its own rate); once."""
        if not self.started:
            self._thread.start()

    def _run(self) -> None:
        next_t = self._clock()
        while not self._stop.is_set():
            ok, image = self._cap.read()
            if not ok:
                self.ended.set()
                return
            now = self._clock()
            # A video frame's time is its place on the video's own timeline (the pacing schedule),
            # not when the decoder happened to return it: a slow first read or a stall must not
            # squeeze frames together. A device frame's time is when it was read.
            stamp = min(next_t, now) if self.period else now
            with self._lock:
                self._frame = (image, stamp)
            if self.notify is not None:
                self.notify()
            if self.period:
                next_t += self.period
                self._stop.wait(max(0.0, next_t - self._clock()))

    def latest(self) -> tuple[np.ndarray, float] | None:
        with self._lock:
            frame, self._frame = self._frame, None
        return frame

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._cap.release()
