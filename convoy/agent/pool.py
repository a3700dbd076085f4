"""The lockstep's follower frames rendered and detected in worker processes, on every core.

In one camera period of a simulated convoy each follower's camera is rendered and its detector runs
on the frame; both depend only on the world at the start of the period, not on what another
follower decides in it, so they can run side by side. The trackers and servos cannot (a follower's
feed-forward is the command the robot ahead chose in the same period) and stay in the caller's
process, in rank order. A :class:`FramePool` holds ``workers`` processes; each has a replica of the
world's renderers (the same settings, robots and seed) and the detectors of the followers dealt to
it (round robin, always the same ones), and turns :class:`~convoy.sim.world.Shot` requests into
views, frame bytes and detections::

    pool = FramePool(sim, world.robots, world.seed, {"aqua-1": DetectorRecipe(robot.detector, folder)},
                     {"aqua-1": 90}, workers=2, followers=["aqua-1"])
    for view, data, dets in pool.run([world.aim("aqua-1")], t): ...   # each as soon as it is made
    pool.close()

Frames are pure functions of a shot (:meth:`~convoy.sim.world.World.expose`), the detector of a
follower sees its frames in the same order as in one process, and it runs on the same decoded
bytes, so a run with workers gives the same figures as one without (``tests/agent/test_pool.py``).
A detector's exception comes back and is raised where the core calls its detector, so the core
counts it as it would in one process. A worker that dies or stops answering is an error naming it.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from convoy.perception.detector import create
from convoy.perception.settings import DetectorSettings
from convoy.sim.settings import SimulationSettings
from convoy.sim.world import RobotSpec, Shot, View, World
from convoy.types import Detection

ANSWER_TIMEOUT_S = 300.0
"""How long one period's frames may take a worker before the pool gives up on it."""


@dataclass(frozen=True)
class DetectorRecipe:
    """How a worker builds a follower's detector: as :func:`convoy.perception.detector.create` would."""

    settings: DetectorSettings
    config_dir: Path


class DeliveredDetector:
    """The detector a core holds when its frames are detected in a pool: :meth:`detect` returns (or
    raises) what the pool's worker computed on that same frame, which :meth:`deliver` hands over."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._pending: tuple[float, list[Detection] | BaseException] | None = None

    def deliver(self, stamp: float, outcome: list[Detection] | BaseException) -> None:
        self._pending = (stamp, outcome)

    def detect(self, image: Any, stamp: float) -> list[Detection]:
        if self._pending is None or self._pending[0] != stamp:
            raise RuntimeError(f"no detections delivered for the frame at t={stamp}")
        _, outcome = self._pending
        self._pending = None
        if isinstance(outcome, BaseException):
            raise outcome
        return outcome


def _detect(detector: Any, data: bytes, stamp: float) -> list[Detection] | BaseException | None:
    """What the core's detector would return on these frame bytes (``None``: the core would not call
    it, the bytes do not decode)."""
    import cv2

    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR) if data else None
    if image is None or image.ndim != 3 or image.shape[2] != 3:
        return None
    try:
        return detector.detect(image, stamp)
    except Exception as exc:  # handed to the core, which counts it as a detector error
        return exc


def _serve(conn, sim: SimulationSettings, robots: Sequence[RobotSpec], seed: int, recipes, quality) -> None:
    """A worker: build its detectors, then answer each list of shots with (view, bytes, detections)."""
    try:
        world = World(sim, robots, seed=seed)
        detectors = {rid: create(r.settings, r.config_dir) for rid, r in recipes.items()}
    except Exception as exc:  # raised again in the caller, as if it had built them itself
        conn.send(("error", exc))
        return
    conn.send(("ready", None))
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        shots, stamp = job
        for shot in shots:  # each frame goes back as soon as it is made: the caller steps it meanwhile
            view = world.expose(shot)
            data = view.encoded(quality[shot.robot])
            dets = _detect(detectors[shot.robot], data, stamp) if shot.robot in detectors else None
            conn.send(("frame", (view, data, dets)))


class FramePool:
    """``workers`` processes rendering (and, for the robots in ``recipes``, detecting) follower frames.

    ``sim``, ``robots`` and ``seed`` are the world's, ``recipes`` maps a follower's id to its
    detector's recipe (a follower without one is only rendered: the oracle's truth is the caller's),
    ``quality`` a robot's JPEG quality where the renderer's JPEG effect is off.
    """

    def __init__(
        self,
        sim: SimulationSettings,
        robots: Sequence[RobotSpec],
        seed: int,
        recipes: Mapping[str, DetectorRecipe],
        quality: Mapping[str, int],
        *,
        workers: int,
        followers: Sequence[str],
    ) -> None:
        if workers < 1:
            raise ValueError(f"a frame pool needs at least one worker, got {workers}")
        workers = min(workers, max(1, len(followers)))
        self._deal = {rid: k % workers for k, rid in enumerate(followers)}
        ctx = mp.get_context("spawn")  # no fork: the caller may hold threads (ONNX Runtime, torch)
        self._conns, self._procs = [], []
        self._owed: dict[int, int] = {}  # frames a worker still has to send for the last call
        try:
            for w in range(workers):
                mine = {rid: r for rid, r in recipes.items() if self._deal.get(rid) == w}
                parent, child = ctx.Pipe()
                proc = ctx.Process(
                    target=_serve,
                    args=(child, sim, tuple(robots), seed, mine, dict(quality)),
                    name=f"convoy-frames-{w}",
                    daemon=True,
                )
                proc.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
            for w in range(workers):
                kind, err = self._answer(w)
                if kind != "ready":
                    raise err
        except BaseException:
            self.close()
            raise

    def _died(self, w: int) -> RuntimeError:
        proc = self._procs[w]
        proc.join(1.0)
        return RuntimeError(f"frame worker {w} (pid {proc.pid}) died (exit code {proc.exitcode})")

    def _answer(self, w: int):
        conn, proc = self._conns[w], self._procs[w]
        try:
            if not conn.poll(ANSWER_TIMEOUT_S):
                raise RuntimeError(f"frame worker {w} (pid {proc.pid}) gave no answer in {ANSWER_TIMEOUT_S:.0f} s")
            return conn.recv()
        except (EOFError, OSError):
            raise self._died(w) from None

    def run(
        self, shots: Sequence[Shot], stamp: float
    ) -> Iterator[tuple[View, bytes, list[Detection] | BaseException | None]]:
        """Each shot's view, frame bytes and detections (``None``: not detected here), in the shots'
        order, each as soon as its worker has made it (so the caller can step the first follower
        while the others render); the detectors are given ``stamp`` as the frame's time (the
        caller's clock, as its cores are). Frames of an earlier call not taken are dropped first."""
        self._drain()
        deal = [self._deal[shot.robot] for shot in shots]
        for w in range(len(self._procs)):
            lot = [shot for shot, d in zip(shots, deal, strict=True) if d == w]
            if lot:
                try:
                    self._conns[w].send((lot, stamp))
                except OSError:
                    raise self._died(w) from None
                self._owed[w] = len(lot)
        return self._frames(deal)

    def _frames(self, deal: list[int]) -> Iterator[Any]:
        for w in deal:  # a worker sends its frames in the order of its lot, which is the shots' order
            kind, frame = self._answer(w)
            self._owed[w] -= 1
            if kind != "frame":
                raise RuntimeError(f"frame worker {w}: {frame}")
            yield frame

    def _drain(self) -> None:
        for w, n in self._owed.items():
            for _ in range(n):
                self._answer(w)
        self._owed = {}

    def close(self) -> None:
        """Stop the workers (idempotent)."""
        for conn in self._conns:
            try:
                conn.send(None)
            except (OSError, ValueError):
                pass
        for proc in self._procs:
            proc.join(5.0)
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []
