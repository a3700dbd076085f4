"""The paper's figures from a recording: plots and the demo's per-follower summary.

A recording is fed, in log-time order, through a :class:`~convoy.shore.station.ShoreStation` that
never opens a session (:meth:`ShoreStation.hear`), with the demo's :class:`ConvoyRecorder`, so the
summary is computed by the same code from the same messages as the demo's, with the same warm-up
left out. The chain is the robots in rank order (their liveliness keys), as the demo takes it from
its topology. Plots (matplotlib, Agg):

- ``trajectories.png``: top-down (x, y) of every robot from the world's truth,
- ``distance.png``: each follower's distance to the robot ahead over time,
- ``modes.png``: each follower's mode over time (its states),
- ``track_lengths.png``: the histogram of track lengths (the paper's: runs of true positives with
  at most 3 s of interruption, :class:`convoy.eval.convoy.FollowerStats`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import msgpack

from convoy.settings import ConfigError
from convoy.shore.recorder import ConvoyRecorder
from convoy.shore.recording import Recording
from convoy.shore.station import ShoreStation
from convoy.transport import NetworkOptions
from convoy.wire import State, WireError, decode, keys

DEFAULT_WARMUP_S = 3.0  # as convoy demo
MODE_COLOURS = {
    "leading": "tab:blue",
    "following": "tab:green",
    "searching": "tab:orange",
    "stopped": "tab:red",
    "orphaned": "tab:purple",
    "starting": "tab:grey",
}


@dataclass
class Replayed:
    """A recording heard again: the station's recorder (truth, telemetry), the chain and the modes."""

    fleet: str
    chain: list[str]
    recorder: ConvoyRecorder  # its truths without the warm-up (the summary's)
    truths: list  # every truth of the recording (the plots')
    modes: dict[str, list[tuple[float, str]]]  # robot → (t, mode) from its states
    warmup_s: float


def fleet_of(rec: Recording) -> str:
    for topic in rec.counts():
        parts = topic.split("/")
        if len(parts) > 2 and parts[0] == keys.ROOT:
            return parts[1]
    raise ConfigError(f"{rec.path}: no convoy key in the recording")


def hear(rec: Recording, warmup_s: float = DEFAULT_WARMUP_S) -> Replayed:
    """Feed a recording through a session-less station, as the demo's station heard it live."""
    fleet = fleet_of(rec)
    ranks: dict[str, int] = {}
    for topic in rec.counts():
        if (parsed := keys.parse_alive(fleet, topic)) is not None:
            ranks[parsed[1]] = min(parsed[0], ranks.get(parsed[1], parsed[0]))
    chain = sorted(ranks, key=lambda r: (ranks[r], r))
    recorder = ConvoyRecorder(chain)
    station = ShoreStation(NetworkOptions(fleet=fleet), recorder)
    modes: dict[str, list[tuple[float, str]]] = {}
    for topic, meta, log_time, _seq, data in rec:
        if meta.get("liveliness") == "true":
            station.hear_alive(topic, msgpack.unpackb(data).get("alive") is True, log_time / 1e9, log_time)
            continue
        station.hear(topic, data, log_time / 1e9, log_time)
        if topic.endswith("/state"):
            try:
                msg = decode(data, expect=State)
            except WireError:
                continue
            modes.setdefault(msg.sender, []).append((msg.t, msg.mode))  # type: ignore[attr-defined]
    truths = sorted(recorder.truths, key=lambda m: m.t)
    recorder.trim(warmup_s)
    return Replayed(fleet, chain, recorder, truths, modes, warmup_s)


def report(rec: Recording, out: Path, warmup_s: float = DEFAULT_WARMUP_S) -> dict:
    """Write the four plots and ``summary.json`` into ``out``; the summary (also returned)."""
    heard = hear(rec, warmup_s)
    out.mkdir(parents=True, exist_ok=True)
    stats = heard.recorder.stats()
    result = {
        "file": str(rec.path),
        "fleet": heard.fleet,
        "complete": rec.complete,
        "recovered_s": round(rec.seconds, 3),
        "messages": rec.raw,
        "chain": heard.chain,
        "followers": [s.summary() for s in stats.values()],
        "channels": rec.counts(),
        "plots": [],
    }
    for name, draw in (
        ("trajectories", _trajectories),
        ("distance", _distance),
        ("modes", _modes),
        ("track_lengths", _track_lengths),
    ):
        path = out / f"{name}.png"
        draw(heard, stats, path)
        result["plots"].append(str(path))
    (out / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def _figure(title: str, xlabel: str, ylabel: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5), dpi=100)
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return plt, fig, ax


def _save(plt, fig, ax, path: Path) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _t0(heard: Replayed) -> float:
    return heard.truths[0].t if heard.truths else min((m[0][0] for m in heard.modes.values() if m), default=0.0)


def _warmup(ax, heard: Replayed) -> None:
    if heard.warmup_s > 0:
        ax.axvline(heard.warmup_s, color="grey", linestyle="--", linewidth=1, label="end of warm-up (not in summary)")


def _trajectories(heard: Replayed, _stats, path: Path) -> None:
    plt, fig, ax = _figure("Top-down trajectories (world truth)", "x (m)", "y (m)")
    for robot in heard.chain:
        xy = [(tr.poses[robot].x, tr.poses[robot].y) for tr in heard.truths if robot in tr.poses]
        if xy:
            ax.plot([p[0] for p in xy], [p[1] for p in xy], label=robot)
            ax.plot(*xy[-1], "o", color=ax.lines[-1].get_color())
    ax.set_aspect("equal", adjustable="datalim")
    _save(plt, fig, ax, path)


def _distance(heard: Replayed, _stats, path: Path) -> None:
    plt, fig, ax = _figure("Distance to the robot ahead", "time (s)", "distance (m)")
    t0 = _t0(heard)
    for ahead, follower in zip(heard.chain, heard.chain[1:]):
        pts = [
            (tr.t - t0, math.dist(*((tr.poses[r].x, tr.poses[r].y, tr.poses[r].z) for r in (follower, ahead))))
            for tr in heard.truths
            if follower in tr.poses and ahead in tr.poses
        ]
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], label=f"{follower} → {ahead}")
    _warmup(ax, heard)
    _save(plt, fig, ax, path)


def _modes(heard: Replayed, _stats, path: Path) -> None:
    plt, fig, ax = _figure("Mode of each follower", "time (s)", "")
    t0 = _t0(heard)
    followers = heard.chain[1:]
    seen: set[str] = set()
    for row, robot in enumerate(followers):
        points = [(t - t0, m) for t, m in heard.modes.get(robot, [])]
        for (t, mode), (t_next, _) in zip(points, points[1:]):
            ax.broken_barh(
                [(t, t_next - t)],
                (row - 0.4, 0.8),
                color=MODE_COLOURS.get(mode, "black"),
                label=mode if mode not in seen else None,
            )
            seen.add(mode)
    _warmup(ax, heard)
    ax.set_yticks(range(len(followers)), followers)
    _save(plt, fig, ax, path)


def _track_lengths(heard: Replayed, stats, path: Path) -> None:
    plt, fig, ax = _figure("Track lengths (true positives, ≤ 3 s interruption)", "track length (s)", "tracks")
    from matplotlib.ticker import MaxNLocator

    lengths = {r: s.track_lengths() for r, s in stats.items()}
    longest = max((x for v in lengths.values() for x in v), default=0.0)
    width = max(1.0, math.ceil(longest / 20))  # at most ~20 bins of whole seconds, from 0
    bins = [i * width for i in range(int(longest // width) + 2)]
    if any(lengths.values()):
        ax.hist(list(lengths.values()), bins=bins, stacked=True, label=list(lengths))
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    _save(plt, fig, ax, path)
