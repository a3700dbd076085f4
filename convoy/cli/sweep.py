"""``convoy sweep``: the lockstep convoy over a grid of conditions, on Ray (local cores or a cluster).

Every cell of the grid (``--grid KEY=V1,V2`` per factor, any key ``--set`` takes, times ``--seeds``
seeds) runs the same agent code as ``convoy sim``. Results are appended to ``OUT/cells.jsonl`` as
cells finish, so the same command after an interruption runs only the cells that are missing or
failed. At the end: a table (markdown or JSON) on stdout, ``OUT/table.md``, ``OUT/summary.json``
and one heatmap PNG per pair of grid axes (``OUT/heatmap-A-B.png``; a factor alone in its block
against the seed). ``--report`` runs nothing and writes those of the cells already finished (a
sweep stopped before its end); with ``--any-code``, also of those another code made (counted).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import sys
import time
from pathlib import Path

from convoy.eval.sweep import (
    SEED,
    Plan,
    Results,
    aggregate,
    axes_pairs,
    fingerprint,
    load_plan,
    markdown,
    parse_grid,
    run_cell,
    status_of,
    summary,
    table,
    write_heatmap,
)
from convoy.progress import ProgressBar
from convoy.settings import UsageError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plan", type=Path, default=None, help="a sweep plan TOML (e.g. sweeps/robustness.toml)")
    p.add_argument("--topology", type=Path, default=None, help="topology to sweep (with --grid)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2", help="a grid axis; repeatable")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="applied to every cell")
    p.add_argument("--seeds", type=int, default=None, help="seeds per grid point (default: the plan's, else 1)")
    p.add_argument("--seed-base", type=int, default=None, help="first seed (default: the plan's, else 1000)")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per cell (default 300)")
    p.add_argument("--address", default=None, help="join this Ray cluster (e.g. 127.0.0.1:6379) instead of a local one")
    p.add_argument("--workers", type=int, default=0, help="local Ray instance: CPUs to use (default: every core)")
    p.add_argument("--serial", action="store_true", help="run the cells one after another in this process, no Ray")
    p.add_argument("--out", type=Path, required=True, help="results folder (resumed if it holds results)")
    p.add_argument("--format", choices=("markdown", "json"), default="markdown")
    p.add_argument(
        "--report",
        action="store_true",
        help="run nothing: the table, summary and heatmaps of the cells already finished in OUT (a stopped sweep)",
    )
    p.add_argument(
        "--any-code",
        action="store_true",
        help="with --report: also the cells finished by other code, settings or weights (an archived map); counted",
    )


def build_plan(args: argparse.Namespace) -> Plan:
    if args.plan is not None:
        if args.topology is not None or args.grid:
            raise UsageError("give either --plan or --topology with --grid, not both")
        plan = load_plan(args.plan)
    else:
        if args.topology is None or not args.grid:
            raise UsageError("give --plan FILE, or --topology T with at least one --grid KEY=V1,V2")
        plan = Plan(topology=args.topology.resolve(), blocks=(tuple(parse_grid(g) for g in args.grid),))
    names = [f.name for b in plan.blocks for f in b]
    if len(set(names)) != len(names) and args.plan is None:
        raise UsageError("each --grid key may be given once")
    changes = {"sets": plan.sets + tuple(args.set)}
    for attr, value in (("seeds", args.seeds), ("seed_base", args.seed_base), ("duration_s", args.duration)):
        if value is not None:
            changes[attr] = value
    plan = dataclasses.replace(plan, **changes)
    if plan.seeds < 1:
        raise UsageError(f"--seeds must be ≥ 1, got {plan.seeds}")
    if not plan.duration_s > 0:
        raise UsageError(f"--duration must be > 0, got {plan.duration_s}")
    if not plan.topology.is_file():
        raise UsageError(f"topology {plan.topology} does not exist")
    plan.check()
    return plan


class _Progress:
    """Cells done of the total and the time left on stderr: a bar on a terminal, a line per cell otherwise."""

    def __init__(self, total: int, done: int) -> None:
        self.total, self.done, self.started, self.t0 = total, done, done, time.monotonic()
        self.bar = ProgressBar(total, "sweep", completed=done, transient=False)

    def advance(self, record: dict) -> None:
        self.done += 1
        state = status_of(record)
        if self.bar.shown:
            self.bar.advance(f"{record['factors']} seed {record['seed']}: {state}")
            return
        left = (time.monotonic() - self.t0) / (self.done - self.started) * (self.total - self.done)
        print(
            f"convoy sweep: {self.done}/{self.total} {record['factors']} seed {record['seed']}: {state}"
            f" ({record['wall_s']:.0f} s; about {left:.0f} s left)",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        self.bar.close()


def _run_serial(plan: Plan, cells, results: Results, progress: _Progress) -> None:
    for cell in cells:
        record = run_cell(plan.topology, cell)
        results.add(record)
        progress.advance(record)


def _run_ray(plan: Plan, cells, results: Results, progress: _Progress, address: str | None, workers: int) -> dict:
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray

    if address:
        ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
    else:
        ray.init(
            num_cpus=workers or os.cpu_count(),
            include_dashboard=False,
            logging_level=logging.WARNING,
            log_to_driver=False,
        )
    try:
        info = {"ray": ray.__version__, "address": address or "local", "cpus": ray.cluster_resources().get("CPU", 0)}
        task = ray.remote(num_cpus=1, max_retries=0)(run_cell)
        pending = {task.remote(plan.topology, c): c for c in cells}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                cell = pending.pop(ref)
                try:
                    record = ray.get(ref)
                except Exception as exc:  # the worker process died (killed, out of memory, segfault)
                    first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                    record = {
                        **cell.describe(),
                        "duration_s": cell.duration_s,
                        "status": "failed",
                        "error": f"{type(exc).__name__}: {first}"[:500],
                        "wall_s": 0.0,
                    }
                results.add(record)
                progress.advance(record)
        return info
    finally:
        ray.shutdown()


def run(args: argparse.Namespace) -> int:
    plan = build_plan(args)
    cells = plan.cells()
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        results = Results(args.out / "cells.jsonl", {c.id: fingerprint(plan.topology, c) for c in cells})
    except OSError as exc:
        raise UsageError(f"--out {args.out}: {exc.strerror or exc}") from None
    todo = results.missing(cells)
    retried = sum(results.current(c) for c in todo)  # failed with this code and settings
    stale = sum(c.id in results.records and not results.current(c) for c in todo)
    planned = len(cells)
    if args.any_code and not args.report:
        raise UsageError("--any-code goes with --report (a sweep runs again what other code made)")
    if args.report:  # the cells that ran with this code and settings (any code: every record), failed ones too
        cells = [c for c in cells if results.current(c) or (args.any_code and c.id in results.records)]
        todo = []
        line = f"{planned} cells, {len(cells)} done, reporting those; {planned - len(cells)} not run"
    else:
        line = f"{planned} cells, {planned - len(todo)} already done, {len(todo)} to run"
        if retried:
            line += f" ({retried} failed before: run again)"
    if stale and args.any_code:
        line += f" ({stale} of them made by other code, settings or weights)"
    elif stale:
        line += f" ({stale} done before by other code, settings or weights{'' if args.report else ': run again'})"
    print(f"convoy sweep: {line}", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    progress = _Progress(len(cells), len(cells) - len(todo))
    runner = {"runner": "serial"}
    try:
        if todo and args.serial:
            _run_serial(plan, todo, results, progress)
        elif todo:
            runner = _run_ray(plan, todo, results, progress, args.address, args.workers)
    finally:
        progress.close()
    wall = time.monotonic() - t0
    records = [results.records[c.id] for c in cells]
    names = list(dict.fromkeys(f.name for b in plan.blocks for f in b))
    rows = table(records, names)
    total = {
        **summary(records),
        "planned": planned,
        "ran": len(todo),
        "wall_s": round(wall, 1),
        **runner,
        "duration_s": plan.duration_s,
        "topology": str(plan.topology),
        **({"other_code": stale} if args.any_code else {}),
    }
    (args.out / "table.md").write_text(markdown(rows, names) + "\n")
    (args.out / "summary.json").write_text(json.dumps(total, indent=1) + "\n")
    for a, b in axes_pairs(plan):
        agg = aggregate(records, a, b)
        if not agg["a_values"]:
            continue  # a report before any cell of that block finished
        over = "the other factors" if SEED in (a, b) else "the other factors and seeds"
        write_heatmap(
            agg,
            args.out / f"heatmap-{a}-{b}.png".replace("/", "_"),
            plan.duration_s,
            f"{plan.topology.stem}, {plan.duration_s:.0f} s, worst over {over}",
        )
    if args.format == "json":
        print(json.dumps({"summary": total, "cells": rows}))
    else:
        print(markdown(rows, names))
        print(
            f"\n{total['held']} of {total['cells']} cells held, {total['broke']} broke, {total['beyond_physics']} beyond"
            f" physics, {total['failed']} failed;"
            f" {total['ran']} run in {wall:.0f} s ({args.out})"
        )
    return 1 if total["failed"] else 0
