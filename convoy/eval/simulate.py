"""``convoy sim``: a topology's convoy run in lockstep and scored as the paper scores a field trial."""

from __future__ import annotations

from collections.abc import Callable

from convoy.agent.lockstep import Lockstep
from convoy.eval.convoy import FollowerStats


def simulate(
    topology,
    duration_s: float,
    *,
    detector: str | None = None,
    seed: int | None = None,
    feed_forward: bool | None = None,
    progress: Callable[[float, Callable[[], list[dict]]], None] | None = None,
) -> dict:
    """Run a topology's convoy in lockstep for ``duration_s`` simulated seconds; its figures.

    See :meth:`convoy.agent.lockstep.Lockstep.from_topology` for ``detector``, ``seed`` and
    ``feed_forward``. ``progress(t, followers)`` is called once per simulated second; ``followers()``
    gives the per-follower figures so far (what the result's ``followers`` would be if the run ended now).
    """
    run = Lockstep.from_topology(topology, detector=detector, seed=seed, feed_forward=feed_forward)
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
