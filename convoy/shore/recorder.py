"""Joins what the shore hears into the paper's per-follower figures (demo summary; pure).

The world stamps each rendering step once: the camera frames and the ``sim/truth`` message of
that step carry the same ``t``, and each agent's telemetry repeats its frame's stamp. So truth and
telemetry join exactly on the stamp, without clocks having to agree.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from convoy.agent.lockstep import FollowerStats
from convoy.types import Box
from convoy.wire import Telemetry, Truth


class ConvoyRecorder:
    """Collects truth and telemetry of a fleet whose order is ``chain`` (head first)."""

    def __init__(self, chain: Sequence[str]) -> None:
        self.chain = list(chain)
        self.truths: list[Truth] = []
        self.telemetry: dict[tuple[str, float], Telemetry] = {}

    def on_truth(self, msg: Truth) -> None:
        self.truths.append(msg)

    def on_telemetry(self, msg: Telemetry) -> None:
        self.telemetry[(msg.sender, msg.frame_stamp)] = msg

    def summary(self) -> list[dict]:
        stats = {r: FollowerStats(r) for r in self.chain[1:]}
        for tr in sorted(self.truths, key=lambda m: m.t):
            seen = {(b["observer"], b["target"]): b for b in tr.boxes}
            for ahead, follower in zip(self.chain, self.chain[1:]):
                if follower not in tr.observers:
                    continue  # no frame of this follower's camera at this step (cameras have own rates)
                truth = seen.get((follower, ahead))
                tel = self.telemetry.get((follower, tr.t))
                iou = None
                if truth is not None and tel is not None and tel.track is not None:
                    iou = Box(*tel.track[:4]).iou(Box(*truth["box"]))
                a, b = tr.poses.get(follower), tr.poses.get(ahead)
                dist = math.dist(a[:3], b[:3]) if a and b else math.nan
                area = tel.errors[2] if tel is not None and tel.track is not None else None
                stats[follower].add(tr.t, truth is not None, iou, dist, area)
        return [s.summary() for s in stats.values()]

