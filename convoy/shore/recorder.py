"""Joins what the shore hears into the paper's per-follower figures (demo summary; pure).

The world stamps each rendering step once: the camera frames and the ``sim/truth`` message of
that step carry the same ``t``, and each agent's telemetry repeats its frame's stamp. So truth and
telemetry join exactly on the stamp, without clocks having to agree.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from convoy.eval.convoy import FollowerStats
from convoy.wire import Telemetry, WorldTruth


class ConvoyRecorder:
    """Collects truth and telemetry of a fleet whose order is ``chain`` (head first)."""

    def __init__(self, chain: Sequence[str]) -> None:
        self.chain = list(chain)
        self.truths: list[WorldTruth] = []
        self.telemetry: dict[tuple[str, float], Telemetry] = {}

    def on_truth(self, msg: WorldTruth) -> None:
        self.truths.append(msg)

    def on_telemetry(self, msg: Telemetry) -> None:
        self.telemetry[(msg.sender, msg.frame_stamp)] = msg

    def trim(self, warmup_s: float) -> None:
        """Leave the first ``warmup_s`` seconds of truth (from the first one heard) out of the figures."""
        if self.truths:
            start = min(t.t for t in self.truths) + warmup_s
            self.truths = [t for t in self.truths if t.t >= start]

    def summary(self) -> list[dict]:
        """Per follower (chain order), :meth:`convoy.eval.convoy.FollowerStats.summary`."""
        return [s.summary() for s in self.stats().values()]

    def stats(self) -> dict[str, FollowerStats]:
        """Per follower, its frames joined from truth and telemetry."""
        stats = {r: FollowerStats(r) for r in self.chain[1:]}
        for tr in sorted(self.truths, key=lambda m: m.t):
            seen = {(b.observer, b.target): b for b in tr.boxes}
            for ahead, follower in zip(self.chain, self.chain[1:]):
                if follower not in tr.observers:
                    continue  # no frame of this follower's camera at this step (cameras have own rates)
                truth = seen.get((follower, ahead))
                tel = self.telemetry.get((follower, tr.t))
                track = tel.track if tel is not None else None
                iou = track.box.iou(truth.box) if truth is not None and track is not None else None
                a, b = tr.poses.get(follower), tr.poses.get(ahead)
                dist = math.dist((a.x, a.y, a.z), (b.x, b.y, b.z)) if a and b else math.nan
                stats[follower].add(tr.t, truth is not None, iou, dist, tel.errors.area if track is not None else None)
        return stats
