"""The ``convoy`` command: one console script, subcommands by name.

Each subcommand lives in its own module ``convoy.cli.<name>`` exposing ``add_arguments(parser)`` and
``run(args) -> int``; its one-line help is in :data:`COMMANDS`. Only the module of the command being
run is imported, so ``convoy shore`` never pays for torch or OpenCV, and ``convoy --help`` imports
none of them.

A subcommand reports bad usage or configuration by raising :class:`~convoy.settings.ConfigError` (or
its :class:`~convoy.settings.UsageError`); :func:`main` is the one place that prints it, as the one
line ``convoy <cmd>: <message>``, and returns exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from convoy.settings import ConfigError

COMMANDS = {
    "agent": "run one robot's agent: membership, the chain, perception and control",
    "shore": "watch a fleet: live table of the chain, or --once --format json; --foxglove serves a live view",
    "record": "record every key of a fleet to an MCAP file (raw messages + Foxglove viewable channels)",
    "replay": "put a recording's messages back onto Zenoh in time order (--rate, --loop, --fleet)",
    "report": "the paper's plots and the demo's per-follower summary from a recording",
    "launch": "start every process of a topology (agents, world, router), prefixing their output",
    "router": "run a Zenoh router (the hub of a hub-shaped convoy)",
    "fleet": "make a secured fleet (fleet init): a CA, a key per node, Zenoh configs with mTLS and access control",
    "faultproxy": "a TCP relay in front of an endpoint that cuts, delays, throttles or drops the link on demand",
    "world": "simulate every robot of a topology: camera frames out, commands in, ground truth on sim/truth",
    "render": "render a robot's camera frames in the simulated world (PNG frames + contact sheet)",
    "sim": "run a simulated convoy in lockstep (same agent code, no network) and print per-follower figures",
    "demo": "run the demo: world + three robots + live shore dashboard, then a per-follower summary (--record, --foxglove)",
    "dataset": "generate a labelled dataset (third-person, overlay, first-person) or summarise an existing one",
    "train": "train a detector (reduced_yolo, tiny_yolov2, vgg16a, …) on a labelled dataset",
    "export": "export detector weights to ONNX (checked against PyTorch to 1e-4)",
    "eval": "score detectors on a labelled dataset: accuracy, precision, recall, IoU, LFR, FPS at the P≥0.95 threshold",
    "bench": "run a benchmark and print its figures",
    "compare": "the paper's Table I: every detector by the accuracy protocol, PR curves, confidence vs IoU, speed",
    "sweep": "run the lockstep convoy over a grid of conditions on Ray; a table and heatmaps of what held",
}
"""Every subcommand and its one-line help."""


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand; only ``command``'s module is imported and given its arguments."""
    parser = argparse.ArgumentParser(prog="convoy", description="Underwater multi-robot convoying over Zenoh.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, text in COMMANDS.items():
        p = sub.add_parser(name, help=text, description=text)
        if name == command:
            mod = importlib.import_module(f"convoy.cli.{name}")
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run, _prog=p.prog)
    return parser


def native_stdout_to_stderr() -> None:
    """Send what native libraries write to file descriptor 1 to stderr, keeping ``sys.stdout`` on the real stdout.

    Zenoh's logger (and ONNX Runtime's, Ray's) write to fd 1, so a Zenoh error line could land in
    the middle of ``convoy shore --once --format json``; a command's own output must stay clean.
    """
    try:
        if sys.stdout is None or sys.stdout.fileno() != 1:
            return
    except (OSError, ValueError):  # no real file behind sys.stdout (an embedding host's stream)
        return
    sys.stdout.flush()
    real = os.dup(1)
    os.dup2(2, 1)
    out = open(real, "w", encoding=sys.stdout.encoding, errors=sys.stdout.errors)
    out.reconfigure(line_buffering=os.isatty(real))
    sys.stdout = out


def main(argv: list[str] | None = None) -> int:
    whole_process = argv is None  # the console script, not a caller passing its own arguments
    argv = sys.argv[1:] if argv is None else argv
    command = next((a for a in argv if not a.startswith("-")), None)
    args = build_parser(command).parse_args(argv)
    if whole_process:
        native_stdout_to_stderr()
    try:
        return int(args._run(args) or 0)
    except ConfigError as exc:
        print(f"{args._prog}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
