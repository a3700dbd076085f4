"""``convoy sim``: a topology's convoy run in lockstep and scored as the paper scores a field trial."""

from __future__ import annotations

import math
from collections.abc import Callable

from convoy.agent.lockstep import FollowerFrame, Lockstep
from convoy.eval.convoy import FollowerStats
from convoy.types import Box


def _box(b: Box) -> list[float]:
    return [round(b.cx, 4), round(b.cy, 4), round(b.w, 4), round(b.h, 4)]


def trace_record(frame: FollowerFrame) -> dict:
    """One follower frame as a JSON-able record, for finding out why a follower lost the robot ahead.

    ``truth`` is the robot ahead's true box (None: not in view), ``range_m`` its true range and
    ``contrast`` its contrast against the water (None where the renderer's effects leave it undefined);
    ``detection`` the frame's most confident detection and ``track`` the tracker's box, each
    ``[cx, cy, w, h, confidence]`` (the track adds its staleness, s); ``track_id`` the tracker's id for
    the track (a new one at each restart); ``iou`` the track's IoU with the
    truth; ``on`` the robot whose true box the track overlaps most (IoU ≥ 0.3): the robot ahead, one
    beyond it, or None when the track sits on open water; ``command`` forward, yaw rate, vertical.
    """
    r, truth = frame.result, frame.truth
    det, track = r.detection, r.track
    overlaps = {rid: track.box.iou(t.box) for rid, t in frame.view.truth.items()} if track is not None else {}
    on = max(overlaps, key=overlaps.__getitem__, default=None)
    on = on if on is not None and overlaps[on] >= 0.3 else None
    return {
        "t": round(frame.t, 4),
        "robot": frame.robot,
        "ahead": frame.ahead,
        "truth": _box(truth.box) if truth is not None else None,
        "range_m": round(truth.range_m, 3) if truth is not None else None,
        "contrast": round(truth.contrast, 4) if truth is not None and math.isfinite(truth.contrast) else None,
        "distance_m": round(frame.distance_m, 3),
        "mode": r.mode,
        "detections": r.detections,
        "detection": _box(det.box) + [round(det.confidence, 3)] if det is not None else None,
        "track": _box(track.box) + [round(track.confidence, 3), round(track.stale_s, 3)] if track is not None else None,
        "track_id": track.track_id if track is not None else None,
        "iou": round(track.box.iou(truth.box), 3) if track is not None and truth is not None else None,
        "on": on,
        "command": [round(r.command.forward, 4), round(r.command.yaw_rate, 4), round(r.command.vertical, 4)],
    }


def simulate(
    topology,
    duration_s: float,
    *,
    detector: str | None = None,
    seed: int | None = None,
    feed_forward: bool | None = None,
    progress: Callable[[float, Callable[[], list[dict]]], None] | None = None,
    trace: Callable[[FollowerFrame], None] | None = None,
    workers: int = 0,
) -> dict:
    """Run a topology's convoy in lockstep for ``duration_s`` simulated seconds; its figures.

    See :meth:`convoy.agent.lockstep.Lockstep.from_topology` for ``detector``, ``seed`` and
    ``feed_forward``. ``progress(t, followers)`` is called once per simulated second; ``followers()``
    gives the per-follower figures so far (what the result's ``followers`` would be if the run ended now).
    ``trace(frame)`` is called with every follower frame (see :func:`trace_record`). ``workers`` > 0
    renders and detects the followers' frames in that many processes, with the same figures.
    """
    with Lockstep.from_topology(
        topology, detector=detector, seed=seed, feed_forward=feed_forward, workers=workers
    ) as run:
        return _run(topology, run, duration_s, detector, progress, trace)


def _run(topology, run: Lockstep, duration_s: float, detector, progress, trace) -> dict:
    stats = {core.config.id: FollowerStats(core.config.id) for core in run.cores[1:]}
    steps = int(round(duration_s / run.period))
    next_progress = 1.0
    for _ in range(steps):
        t = run.time
        for frame in run.step():
            track, truth = frame.result.track, frame.truth
            iou = track.box.iou(truth.box) if track is not None and truth is not None else None
            area = frame.result.errors.area if track is not None else None
            stats[frame.robot].add(frame.t, truth is not None, iou, frame.distance_m, area)
            if trace is not None:
                trace(frame)
        if progress is not None and t >= next_progress:
            progress(t, lambda: [s.summary() for s in stats.values()])
            next_progress += 1.0
    return {
        "topology": topology.name,
        "duration_s": round(steps * run.period, 3),
        "seed": run.world.seed,
        "detector": detector or topology.robots[-1].detector.name,
        "followers": [s.summary() for s in stats.values()],
    }
