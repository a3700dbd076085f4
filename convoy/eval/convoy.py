"""A convoy's figures as the paper measures them: per-follower tracks, gaps and distances.

A *track* is the paper's (§VI): a run of true-positive frames with at most ``max_interrupt_s``
(3 s) of interruption. :class:`FollowerStats` accumulates, per camera frame, whether the robot
ahead was in view (ground truth), whether the agent's box was a true positive (IoU ≥ 0.5 with the
true box), the distance to the robot ahead (its mean, and its minimum: the simulation has no
collisions, so a follower that closes to a body length or less has run into the robot ahead) and the
servo's area error; :meth:`FollowerStats.summary`
gives the figures ``convoy sim`` prints (:func:`convoy.eval.simulate.simulate`) and the demo's
shore recorder joins from the network. Pure: times are passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class FollowerStats:
    """Accumulates one follower's frames (call :meth:`add` in time order)."""

    id: str
    max_interrupt_s: float = 3.0
    iou_threshold: float = 0.5
    _frames: int = 0
    _in_view: int = 0
    _last_t: float | None = None
    _last_in_view_t: float | None = None
    _max_gap_s: float = 0.0
    _first_t: float | None = None
    _tracks: list[tuple[float, float]] = field(default_factory=list)  # (start, last true positive)
    _distances: list[float] = field(default_factory=list)
    _area_sq: float = 0.0
    _area_n: int = 0

    def add(self, t: float, in_view: bool, iou: float | None, distance_m: float, area_error: float | None) -> None:
        """One frame at ``t``: truth visibility, IoU of the agent's box (None: no box), range, area error."""
        if self._last_t is not None and t < self._last_t:
            raise ValueError(f"frames must come in time order: got t={t} after t={self._last_t}")
        if self._first_t is None:
            self._first_t = t
            self._last_in_view_t = t
        self._last_t = t
        self._frames += 1
        if in_view:
            self._in_view += 1
            self._last_in_view_t = t
        elif self._last_in_view_t is not None:
            self._max_gap_s = max(self._max_gap_s, t - self._last_in_view_t)
        if in_view and iou is not None and iou >= self.iou_threshold:
            if self._tracks and t - self._tracks[-1][1] <= self.max_interrupt_s:
                self._tracks[-1] = (self._tracks[-1][0], t)
            else:
                self._tracks.append((t, t))
        if math.isfinite(distance_m):
            self._distances.append(distance_m)
        if area_error is not None and math.isfinite(area_error):
            self._area_sq += area_error * area_error
            self._area_n += 1

    def track_lengths(self) -> list[float]:
        """Durations (s) of the paper's tracks so far."""
        return [b - a for a, b in self._tracks]

    def summary(self) -> dict:
        """``{"id", "in_view", "max_gap_s", "mean_track_s", "tracks", "longest_track_s", "mean_distance_m",
        "min_distance_m", "area_error_rms"}``."""
        lengths = self.track_lengths()
        return {
            "id": self.id,
            "in_view": round(self._in_view / self._frames, 4) if self._frames else 0.0,
            "max_gap_s": round(self._max_gap_s, 3),
            "mean_track_s": round(sum(lengths) / len(lengths), 3) if lengths else 0.0,
            "tracks": len(lengths),
            "longest_track_s": round(max(lengths), 3) if lengths else 0.0,
            "mean_distance_m": round(sum(self._distances) / len(self._distances), 3) if self._distances else None,
            "min_distance_m": round(min(self._distances), 3) if self._distances else None,
            "area_error_rms": round(math.sqrt(self._area_sq / self._area_n), 4) if self._area_n else None,
        }
