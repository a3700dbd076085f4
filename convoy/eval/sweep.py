"""A sweep: the lockstep convoy over a grid of conditions, scored cell by cell, resumable.

A *grid* is a list of factors, each a ``--set`` key and its values; a *plan* is one or more grids
(blocks) over one topology, every block the product of its factors, times ``seeds`` seeds. Every
combination is a :class:`Cell` with a stable id (a digest of its overrides, seed and duration), so a
results file written as cells finish (:class:`Results`, JSON lines) tells a restarted sweep what is
left. :func:`run_cell` runs one cell with the same agent code as ``convoy sim`` and never raises:
a failure is a result with its error. :func:`held` applies the convoy's targets; :func:`table`
and :func:`aggregate` turn results into the figures the CLI prints and plots. Pure apart from the
files it is asked to read and write; how cells are spread over processes is the caller's (Ray in
``convoy sweep``).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import time
import traceback
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from convoy.config import load_topology, read_toml
from convoy.eval.plots import pyplot, save_figure
from convoy.eval.provenance import code_digest, weights_digest
from convoy.eval.simulate import simulate
from convoy.files import read_records
from convoy.perception.detector import NetworkDetector
from convoy.perception.detector import create as create_detector
from convoy.settings import ConfigError
from convoy.sim.contrast import contrast_at_range, empty_views
from convoy.sim.robot_model import LENGTH_M
from convoy.sim.water import Water

TARGETS = {"in_view": 0.95, "max_gap_s": 3.0, "mean_track_s": 120.0}
"""The convoy's targets per follower: in view ≥ 95%, no gap over 3 s, mean track ≥ 120 s."""

CONTACT_M = LENGTH_M
"""Centres closer than a shell's length (0.65 m): the follower has run into the robot ahead. The
simulation has no collisions, so a follower that closes in on a robot it draws too small would
otherwise swim through it and still count as following; a cell with contact does not hold."""


@dataclass(frozen=True)
class Value:
    """One value of a factor: its name (for tables and plots) and the overrides it stands for."""

    name: str
    sets: tuple[str, ...]


@dataclass(frozen=True)
class Factor:
    """A grid axis: a name and its values."""

    name: str
    values: tuple[Value, ...]


@dataclass(frozen=True)
class Cell:
    """One run: a value of every factor of its block, a seed and a duration."""

    factors: tuple[tuple[str, str], ...]  # (factor, value name), in grid order
    sets: tuple[str, ...]
    seed: int
    duration_s: float
    id: str = field(init=False)

    def __post_init__(self) -> None:
        text = json.dumps([sorted(self.sets), self.seed, self.duration_s])
        object.__setattr__(self, "id", hashlib.sha256(text.encode()).hexdigest()[:16])

    def describe(self) -> dict:
        return {"cell": self.id, "factors": dict(self.factors), "seed": self.seed, "sets": list(self.sets)}


def split_values(text: str) -> list[str]:
    """``a,b,[1,2]`` → ``["a", "b", "[1,2]"]``: commas inside brackets or quotes do not split."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_grid(text: str) -> Factor:
    """``KEY=V1,V2,…`` (the CLI's ``--grid``) as a factor; an empty key or value is a ``ConfigError``."""
    key, eq, rest = text.partition("=")
    key = key.strip()
    values = split_values(rest) if eq else []
    if not key or not values or any(v == "" for v in values):
        raise ConfigError(f"--grid {text!r}: expected KEY=V1,V2,… with a --set key and non-empty values")
    if len(set(values)) != len(values):
        raise ConfigError(f"--grid {text!r}: a value appears twice")
    return Factor(key, tuple(Value(v, (f"{key}={v}",)) for v in values))


def _plan_factor(name: str, raw: Any, source: str) -> Factor:
    """A plan file's factor: a list of scalars (``name = [v, …]``, name a ``--set`` key) or of tables
    ``{name = "…", set = ["key=value", …]}`` (a named value that stands for several overrides)."""
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{source}: factor {name!r} must be a non-empty list of values, got {raw!r}")
    values = []
    for v in raw:
        if isinstance(v, dict):
            sets = v.get("set")
            if set(v) != {"name", "set"} or not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
                raise ConfigError(
                    f'{source}: factor {name!r}: a table value needs name = "…" and set = ["key=value", …]'
                )
            values.append(Value(str(v["name"]), tuple(sets)))
        elif isinstance(v, (str, int, float, bool)):
            text = json.dumps(v) if isinstance(v, bool) else str(v)
            values.append(Value(text, (f"{name}={text}",)))
        else:
            raise ConfigError(f"{source}: factor {name!r}: value {v!r} must be a string, number or table")
    if len({v.name for v in values}) != len(values):
        raise ConfigError(f"{source}: factor {name!r}: a value name appears twice")
    return Factor(name, tuple(values))


@dataclass(frozen=True)
class Plan:
    """A topology, its blocks of factors, how many seeds from which base, and how long each run is."""

    topology: Path
    blocks: tuple[tuple[Factor, ...], ...]
    seeds: int = 1
    seed_base: int = 1000
    duration_s: float = 300.0
    sets: tuple[str, ...] = ()  # applied to every cell first

    def cells(self) -> list[Cell]:
        out: dict[str, Cell] = {}
        for block in self.blocks:
            for combo in itertools.product(*(f.values for f in block)):
                for k in range(self.seeds):
                    cell = Cell(
                        tuple((f.name, v.name) for f, v in zip(block, combo, strict=True)),
                        self.sets + tuple(s for v in combo for s in v.sets),
                        self.seed_base + k,
                        self.duration_s,
                    )
                    out.setdefault(cell.id, cell)  # blocks may share cells (e.g. the baseline)
        return list(out.values())

    def check(self) -> None:
        """Load the topology with every value of every factor, so a bad key or value fails before any run."""
        for block in self.blocks:
            for f in block:
                for v in f.values:
                    try:
                        load_topology(self.topology, self.sets + v.sets)
                    except ConfigError as exc:
                        raise ConfigError(f"grid {f.name}={v.name}: {exc}") from None


def load_plan(path: Path) -> Plan:
    """A plan TOML: ``topology`` (relative to the file), ``duration_s``, ``seeds``, ``seed_base``,
    ``set = [...]`` and one ``[[block]]`` table per grid, ``factor = [values]`` each."""
    raw = read_toml(path)
    source = str(path)
    unknown = set(raw) - {"topology", "duration_s", "seeds", "seed_base", "set", "block", "description"}
    if unknown:
        raise ConfigError(f"{source}: unknown key {sorted(unknown)[0]!r}")
    if "topology" not in raw or not raw.get("block"):
        raise ConfigError(f'{source}: a plan needs topology = "…" and at least one [[block]]')
    blocks = tuple(
        tuple(_plan_factor(name, values, source) for name, values in block.items()) for block in raw["block"]
    )
    return Plan(
        topology=(path.parent / raw["topology"]).resolve(),
        blocks=blocks,
        seeds=int(raw.get("seeds", 1)),
        seed_base=int(raw.get("seed_base", 1000)),
        duration_s=float(raw.get("duration_s", 300.0)),
        sets=tuple(raw.get("set", ())),
    )


def held(result: dict, duration_s: float) -> tuple[bool, list[str]]:
    """Whether every follower met the targets, and the reasons it did not (one per failure).

    The mean-track target is 120 s, or 80% of the run for runs shorter than 150 s. A follower whose
    centre came closer than :data:`CONTACT_M` to the robot ahead's does not hold either (results
    from before ``min_distance_m`` was recorded are judged by the three targets alone).
    """
    min_track = min(TARGETS["mean_track_s"], 0.8 * duration_s)
    reasons = []
    for f in result.get("followers", []):
        if f["in_view"] < TARGETS["in_view"]:
            reasons.append(f"{f['id']} in view {100 * f['in_view']:.1f}%")
        if f["max_gap_s"] > TARGETS["max_gap_s"]:
            reasons.append(f"{f['id']} gap {f['max_gap_s']:.1f} s")
        if f["mean_track_s"] < min_track:
            reasons.append(f"{f['id']} mean track {f['mean_track_s']:.0f} s")
        closest = f.get("min_distance_m")
        if closest is not None and closest < CONTACT_M:
            reasons.append(f"{f['id']} ran into the robot ahead ({closest:.2f} m)")
    return not reasons, reasons


def _scene(sim, camera) -> dict:
    """A follower's camera in the simulation's scene, as :mod:`convoy.sim.contrast` takes it."""
    return {"depth_m": sim.depth_m, "background": sim.background, "floor_depth_m": sim.floor_depth_m, "camera": camera}


def following_contrast(topology) -> dict[str, float]:
    """Per follower: the contrast of the robot ahead of it at the convoy's spacing, in its water
    (:func:`convoy.sim.contrast.contrast_at_range`)."""
    sim = topology.simulation
    water = Water.of_type(sim.water, sim.turbidity)
    out = {}
    for ahead, robot in itertools.pairwise(topology.robots):
        c = contrast_at_range(water, ahead.body.appearance, sim.spacing_m, **_scene(sim, robot.camera))
        out[robot.id] = round(c, 4)
    return out


def following_phantoms(topology, seed: int, frames: int = 8) -> dict[str, list[float] | None]:
    """Per follower: ``[share fired, top confidence, threshold]`` of its detector on ``frames``
    robot-free views of its water (:func:`convoy.sim.contrast.empty_views`, rendered from ``seed``):
    the share of those frames with a detection at or above the detector's threshold (a robot seen
    where there is none), the highest confidence of any detection on them, and the threshold. None for a detector
    without a confidence threshold (MDPM, model-free)."""
    sim = topology.simulation
    water = Water.of_type(sim.water, sim.turbidity)
    out: dict[str, list[float] | None] = {}
    seen: dict[str, list[float] | None] = {}  # followers alike in camera and detector see alike
    for robot, path in zip(topology.robots[1:], topology.robot_files[1:], strict=True):
        key = repr((robot.camera, robot.detector, path.parent))
        if key not in seen:
            seen[key] = _phantom(robot, path.parent, sim, water, frames, seed)
        out[robot.id] = seen[key]
    return out


def _phantom(robot, base_dir: Path, sim, water: Water, frames: int, seed: int) -> list[float] | None:
    det = create_detector(robot.detector, base_dir)
    if not isinstance(det, NetworkDetector):
        return None
    views = empty_views(water, frames, **_scene(sim, robot.camera), seed=seed)
    tops = [max((d.confidence for d in det.decode(raw, 0.0)), default=0.0) for raw in det.infer(views)]
    fired = sum(1 for c in tops if c >= det.threshold) / len(tops)
    return [round(fired, 3), round(max(tops), 3), round(det.threshold, 3)]


PHANTOM_SHARE = 0.5
"""A broken cell is said to have a detector firing on empty water when it fires on this share of the
robot-free frames or more (a detector at its P ≥ 0.95 threshold fires on some empty frames anyway)."""


def phantom_reason(record: dict) -> str | None:
    """Why a cell may have broken that its figures do not say: the follower whose detector fired on
    the largest share of robot-free views of its water, when that share is ``PHANTOM_SHARE`` or more."""
    seen = [
        (v[0], v[1], rid) for rid, v in (record.get("phantom") or {}).items() if v is not None and v[0] >= PHANTOM_SHARE
    ]
    if not seen:
        return None
    share, top, rid = max(seen)
    return f"{rid}'s detector fires on {share:.0%} of robot-free frames of this water (up to {top:.2f})"


def run_cell(topology: Path, cell: Cell) -> dict:
    """Run one cell; its record for the results file (``status`` ok or failed, never an exception)."""
    t0 = time.perf_counter()
    record = {**cell.describe(), "duration_s": cell.duration_s, "pid": os.getpid()}
    try:
        topo = load_topology(topology, cell.sets)
        result = simulate(topo, cell.duration_s, seed=cell.seed)
        contrast = following_contrast(topo)
        phantom = following_phantoms(topo, cell.seed)
    except Exception as exc:  # a cell that raises is reported with its error; the sweep goes on
        last = traceback.extract_tb(exc.__traceback__)[-1:] or [None]
        where = f" at {Path(last[0].filename).name}:{last[0].lineno}" if last[0] is not None else ""
        return {
            **record,
            "status": "failed",
            "error": f"{type(exc).__name__}: {exc}{where}",
            "wall_s": round(time.perf_counter() - t0, 2),
        }
    ok, reasons = held(result, cell.duration_s)
    floor = topo.simulation.visibility_contrast
    return {
        **record,
        "status": "ok",
        "held": ok,
        "reasons": reasons,
        "contrast": contrast,
        "contrast_floor": floor,
        "beyond_physics": not ok and min(contrast.values()) < floor,
        "phantom": phantom,
        "followers": result["followers"],
        "detector": result["detector"],
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def fingerprint(topology: Path, cell: Cell) -> str:
    """What a cell's result depends on besides its id: the convoy code, the cell's loaded settings
    (topology, robot files and overrides) and the weights files its followers load. A result with
    another fingerprint was made by other code or settings and is not reused."""
    h = hashlib.sha256(code_digest().encode())
    try:
        topo = load_topology(topology, cell.sets)
    except (ConfigError, OSError) as exc:  # the cell will fail and say so; fingerprint the failure
        h.update(f"{type(exc).__name__}: {exc}".encode())
        return h.hexdigest()[:16]
    h.update(repr(topo).encode())
    for robot, path in zip(topo.robots[1:], topo.robot_files[1:], strict=True):
        h.update(weights_digest(robot.detector, path.parent).encode())
    return h.hexdigest()[:16]


class Results:
    """The sweep's results file: one JSON line per finished cell, appended and flushed as it finishes.

    Reading skips a torn last line (a sweep killed while writing), so a restart re-runs that cell. A
    cell counts as done only when it finished (a failed cell runs again) and its record carries the
    fingerprint it has now (:func:`fingerprint`): a sweep restarted after the code, the settings or
    the weights changed runs those cells again. The last record of a cell is the one that counts.
    """

    def __init__(self, path: Path, fingerprints: dict[str, str] | None = None) -> None:
        self.path = path
        self.fingerprints = fingerprints or {}
        self.records: dict[str, dict] = {rec["cell"]: rec for rec in read_records(path, "cell")}

    def add(self, record: dict) -> None:
        """Append ``record``, with its cell's fingerprint when one was given."""
        if record["cell"] in self.fingerprints:
            record = {**record, "fingerprint": self.fingerprints[record["cell"]]}
        self.records[record["cell"]] = record
        with self.path.open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(record) + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def current(self, cell: Cell) -> bool:
        """Whether ``cell`` has a record made with the fingerprint it has now (ok or failed)."""
        rec = self.records.get(cell.id)
        return rec is not None and (
            cell.id not in self.fingerprints or rec.get("fingerprint") == self.fingerprints[cell.id]
        )

    def missing(self, cells: Iterable[Cell]) -> list[Cell]:
        """The cells with no current record (:meth:`current`), or a failed one (it may have been the
        machine's failure: a Ray node that died)."""
        return [c for c in cells if not (self.current(c) and self.records[c.id].get("status") == "ok")]


def status_of(record: dict) -> str:
    """``held``, ``broke``, ``beyond physics`` (broke, and the robot ahead's contrast at the
    spacing is below the world's visibility floor) or ``failed``."""
    if record.get("status") != "ok":
        return "failed"
    if record.get("held"):
        return "held"
    return "beyond physics" if record.get("beyond_physics") else "broke"


def worst(record: dict) -> dict:
    """The cell's worst follower figures: lowest in view, longest gap, shortest mean track."""
    fs = record.get("followers") or []
    if record.get("status") != "ok" or not fs:
        return {"in_view": math.nan, "max_gap_s": math.nan, "mean_track_s": math.nan, "worst": ""}
    low = min(fs, key=lambda f: (f["in_view"], -f["max_gap_s"]))
    return {
        "in_view": min(f["in_view"] for f in fs),
        "max_gap_s": max(f["max_gap_s"] for f in fs),
        "mean_track_s": min(f["mean_track_s"] for f in fs),
        "worst": low["id"],
    }


def table(records: Sequence[dict], factor_names: Sequence[str]) -> list[dict]:
    """One row per cell: its factor values, seed, worst-follower figures, held or failed."""
    rows = []
    for r in records:
        w = worst(r)
        status = status_of(r)
        phantom = phantom_reason(r) if status == "broke" else None
        rows.append(
            {
                **{n: r["factors"].get(n, "") for n in factor_names},
                "seed": r["seed"],
                **w,
                "contrast": min(r["contrast"].values()) if r.get("contrast") else math.nan,
                "status": status,
                "why": r.get("error") or "; ".join(([phantom] if phantom else []) + r.get("reasons", [])[:3]),
            }
        )
    return rows


def markdown(rows: Sequence[dict], factor_names: Sequence[str]) -> str:
    head = [
        *factor_names,
        "seed",
        "worst in view",
        "longest gap s",
        "shortest mean track s",
        "worst",
        "contrast",
        "status",
        "why",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [str(r[n]) for n in factor_names] + [str(r["seed"])]
        cells += [
            "-" if math.isnan(r[k]) else f"{r[k]:{fmt}}"
            for k, fmt in (("in_view", ".1%"), ("max_gap_s", ".1f"), ("mean_track_s", ".0f"))
        ]
        cells += [
            r["worst"],
            "-" if math.isnan(r["contrast"]) else f"{r['contrast']:.3f}",
            r["status"],
            r["why"].replace("|", "/"),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary(records: Sequence[dict]) -> dict:
    ok = [r for r in records if r.get("status") == "ok"]
    n_held = sum(1 for r in ok if r.get("held"))
    beyond = sum(1 for r in ok if r.get("beyond_physics"))
    return {
        "cells": len(records),
        "held": n_held,
        "broke": sum(1 for r in ok if not r.get("held") and not r.get("beyond_physics")),
        "beyond_physics": beyond,
        "failed": len(records) - len(ok),
        "held_of_allowed": round(n_held / max(1, len(records) - beyond), 4),
        "cpu_s": round(sum(r.get("wall_s", 0.0) for r in records), 1),
    }


METRICS = {
    "in_view": ("worst follower in view", "min"),
    "max_gap_s": ("longest gap, s", "max"),
    "mean_track_s": ("shortest mean track, s", "min"),
    "held": ("cells held", "mean"),
}


SEED = "seed"
"""The axis :func:`axes_pairs` pairs with the one factor of a block that has no other: each cell's seed."""


def _axis_value(record: dict, name: str) -> str | None:
    if name == SEED:
        return str(record["seed"])
    return record["factors"].get(name)


def aggregate(records: Sequence[dict], a: str, b: str) -> dict[str, Any]:
    """Over factors ``a`` × ``b`` (either may be :data:`SEED`): each metric per (a value, b value),
    taken worst over the other factors and seeds (``held``: the fraction of cells held). Cells
    lacking either factor are left out."""
    cells: dict[tuple[str, str], list[dict]] = {}
    a_vals: list[str] = []
    b_vals: list[str] = []
    for r in records:
        fa, fb = _axis_value(r, a), _axis_value(r, b)
        if fa is None or fb is None:
            continue
        a_vals += [fa] if fa not in a_vals else []
        b_vals += [fb] if fb not in b_vals else []
        cells.setdefault((fa, fb), []).append(r)
    a_vals, b_vals = (sorted(v, key=int) if n == SEED else v for n, v in ((a, a_vals), (b, b_vals)))
    grids: dict[str, list[list[float]]] = {}
    for metric, (_, how) in METRICS.items():
        grid = []
        for va in a_vals:
            row = []
            for vb in b_vals:
                rs = cells.get((va, vb), [])
                if metric == "held":
                    vals = [1.0 if r.get("status") == "ok" and r.get("held") else 0.0 for r in rs]
                else:
                    vals = [worst(r)[metric] for r in rs if r.get("status") == "ok"]
                vals = [v for v in vals if not math.isnan(v)]
                row.append(math.nan if not vals else {"min": min, "max": max}.get(how, lambda x: sum(x) / len(x))(vals))
            grid.append(row)
        grids[metric] = grid
    return {"a": a, "b": b, "a_values": a_vals, "b_values": b_vals, "grids": grids}


def write_heatmap(agg: dict, path: Path, duration_s: float, title: str = "") -> None:
    """The four metrics of :func:`aggregate` as one PNG of four heatmaps: green where the targets hold,
    yellow on a target, red beyond it (for cells held the target is 95%)."""
    from matplotlib.colors import TwoSlopeNorm

    plt = pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(4.2 * 4, 0.5 * len(agg["a_values"]) + 2.4), squeeze=False)
    track = min(TARGETS["mean_track_s"], 0.8 * duration_s)
    # (worst, target, best): the colour turns from red to green at the target, yellow on it.
    ranges = {
        "in_view": (0.5, TARGETS["in_view"], 1.0, "RdYlGn"),
        "max_gap_s": (0.0, TARGETS["max_gap_s"], 4 * TARGETS["max_gap_s"], "RdYlGn_r"),
        "mean_track_s": (0.0, track, max(duration_s, 1.25 * track), "RdYlGn"),
        "held": (0.0, 0.95, 1.0, "RdYlGn"),
    }
    for ax, (metric, (label, _)) in zip(axes[0], METRICS.items(), strict=True):
        data = np.array(agg["grids"][metric], dtype=float)
        lo, mid, hi, cmap = ranges[metric]
        ax.imshow(np.ma.masked_invalid(data), cmap=cmap, norm=TwoSlopeNorm(mid, lo, hi), aspect="auto")
        ax.set_xticks(range(len(agg["b_values"])), agg["b_values"], rotation=45, ha="right", fontsize=8)
        ax.set_yticks(range(len(agg["a_values"])), agg["a_values"], fontsize=8)
        ax.set_xlabel(agg["b"], fontsize=8)
        ax.set_ylabel(agg["a"], fontsize=8)
        ax.set_title(label, fontsize=9)
        for i in range(data.shape[0]):
            for j in range(data.shape[1]):
                v = data[i, j]
                txt = "-" if math.isnan(v) else (f"{v:.0%}" if metric in ("in_view", "held") else f"{v:.0f}")
                ax.text(j, i, txt, ha="center", va="center", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    save_figure(plt, fig, path, dpi=110)


def axes_pairs(plan: Plan) -> list[tuple[str, str]]:
    """Every pair of factors that share a block and have more than one value there; a block with
    only one such factor pairs it with :data:`SEED`, so its cells are drawn one by one too."""
    pairs: list[tuple[str, str]] = []
    for block in plan.blocks:
        names = [f.name for f in block if len(f.values) > 1]
        found = list(itertools.combinations(names, 2)) if len(names) > 1 else [(n, SEED) for n in names]
        pairs += [p for p in found if p not in pairs]
    return pairs
