"""The ``convoy`` command: one console script, subcommands by name.

Each subcommand lives in its own module ``convoy.cli.<name>`` exposing ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``. Those modules import only light things at
module level (argparse, the settings types); heavy work (torch, the renderer, Zenoh sessions)
happens inside ``run``, so ``convoy shore`` starts fast and never imports torch.

A subcommand reports bad usage or configuration by raising :class:`~convoy.settings.ConfigError` (or
its :class:`~convoy.settings.UsageError`); :func:`main` is the one place that prints it, as the one
line ``convoy <cmd>: <message>``, and returns exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from convoy.settings import ConfigError

COMMANDS = (
    "agent",
    "shore",
    "launch",
    "router",
    "world",
    "render",
    "sim",
    "demo",
    "dataset",
    "train",
    "export",
    "eval",
    "bench",
)


def _available() -> dict[str, object]:
    mods = {}
    for name in COMMANDS:
        try:
            mods[name] = importlib.import_module(f"convoy.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"convoy.cli.{name}":
                raise
    return mods


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="convoy", description="Underwater multi-robot convoying over Zenoh.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, mod in _available().items():
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run, _prog=p.prog)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except ConfigError as exc:
        print(f"{args._prog}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
