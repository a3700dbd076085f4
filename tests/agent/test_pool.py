"""The frame pool: follower frames rendered and detected in worker processes give the same run."""

from __future__ import annotations

import os
import signal

import pytest

from convoy.agent.core import AgentCore
from convoy.agent.lockstep import Lockstep
from convoy.agent.pool import DeliveredDetector, _detect
from convoy.config import load_topology
from convoy.eval.simulate import simulate, trace_record
from convoy.perception.models.weights import WeightsError
from convoy.sim.world import encode_jpeg
from convoy.types import Box, Detection
from tests.conftest import ROOT

DEMO = ROOT / "topology" / "demo.toml"


def _trace(workers: int, seconds: float, detector: str | None = None) -> list[dict]:
    records: list[dict] = []
    with Lockstep.from_topology(load_topology(DEMO), detector=detector, workers=workers) as run:
        while run.time < seconds:
            records.extend(trace_record(f) for f in run.step())
    return records


def test_two_workers_give_the_same_frames_detections_tracks_and_commands_as_one_process() -> None:
    alone = _trace(0, 4.0)
    pooled = _trace(2, 4.0)
    assert len(alone) == len(pooled) > 100
    assert any(r["detection"] is not None for r in alone)  # the real detector ran and found the robot ahead
    for a, b in zip(alone, pooled, strict=True):
        assert a == b, f"{a['robot']} at t={a['t']}"


def test_the_oracle_runs_in_the_callers_process_and_still_gives_the_same_run() -> None:
    assert _trace(0, 2.0, detector="oracle") == _trace(1, 2.0, detector="oracle")


def test_simulate_with_workers_gives_the_same_figures() -> None:
    topo = load_topology(DEMO)
    assert simulate(topo, 3.0, workers=2) == simulate(topo, 3.0)


def test_weights_that_do_not_load_raise_the_same_error_as_in_one_process(tmp_path) -> None:
    bad = tmp_path / "broken.onnx"
    bad.write_bytes(b"not a model")
    topo = load_topology(DEMO, [f"robots.detector.weights={bad}"])
    with pytest.raises(WeightsError) as alone:
        Lockstep.from_topology(topo)
    with pytest.raises(WeightsError) as pooled:
        Lockstep.from_topology(topo, workers=1)
    assert str(bad) in str(alone.value) and str(pooled.value) == str(alone.value)


def test_a_worker_that_dies_is_an_error_naming_it() -> None:
    with Lockstep.from_topology(load_topology(DEMO), workers=1) as run:
        run.step()
        pid = run.pool._procs[0].pid
        os.kill(pid, signal.SIGKILL)
        with pytest.raises(RuntimeError, match=rf"frame worker 0 \(pid {pid}\) died"):
            run.step()


class _Failing:
    def detect(self, image, stamp):
        raise RuntimeError("the model fell over")


def test_a_detector_that_raises_in_a_worker_is_counted_by_the_core_as_in_one_process() -> None:
    topo = load_topology(DEMO)
    import numpy as np

    robot = topo.robots[1]
    image = np.full((robot.camera.height, robot.camera.width, 3), 90, np.uint8)
    data = encode_jpeg(image, 90)
    outcome = _detect(_Failing(), data, 0.5)
    assert isinstance(outcome, RuntimeError)
    assert _detect(_Failing(), b"\xff\xd8 not a jpeg", 0.5) is None  # the core would not call its detector

    from convoy.agent.build import build_core

    delivered = DeliveredDetector("reduced_yolo")
    core: AgentCore = build_core(robot, topo.robot_files[1].parent, detector=delivered)
    core.set_context(True)
    delivered.deliver(0.5, outcome)
    result = core.step_encoded(data, 0.5, 0.5)
    assert core.counters["detector_error"] == 1 and result.issue == "detector_error: RuntimeError"

    delivered.deliver(0.6, [Detection(Box(0.5, 0.5, 0.2, 0.15), 0.9)])
    assert core.step_encoded(data, 0.6, 0.6).detections == 1
    with pytest.raises(RuntimeError, match="no detections delivered"):
        delivered.detect(image, 0.7)
