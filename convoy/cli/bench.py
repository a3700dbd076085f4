"""``convoy bench TARGET``: benchmarks that print figures (JSON or a table); they are not tests."""

from __future__ import annotations

import argparse
import importlib
import json

TARGETS = ("transport", "render", "detect", "agent", "tracker", "accuracy", "reach")
"""Modules of :mod:`convoy.bench`, one per target."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="target", metavar="TARGET", required=True)
    for name in TARGETS:
        modname = f"convoy.bench.{name}"
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname:
                raise
            continue
        first = mod.__doc__.strip().splitlines()[0] if mod.__doc__ else name
        bp = sub.add_parser(name, help=first.replace("%", "%%"))  # argparse formats help with %
        bp.add_argument("--format", choices=("json", "table"), default="table")
        mod.add_arguments(bp)
        bp.set_defaults(_bench=mod.run, _prog=bp.prog)


def _table(result: dict | list[dict]) -> str:
    return "\n".join(
        "  ".join(f"{k}={v}" for k, v in row.items()) for row in (result if isinstance(result, list) else [result])
    )


def run(args: argparse.Namespace) -> int:
    result = args._bench(args)
    print(json.dumps(result) if args.format == "json" else _table(result), flush=True)
    return 0
