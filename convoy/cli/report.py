"""``convoy report FILE --out DIR``: the paper's plots and the demo's per-follower summary from a recording.

Writes ``trajectories.png``, ``distance.png``, ``modes.png``, ``track_lengths.png`` and
``summary.json`` into DIR and prints the summary as JSON (``followers`` is what ``convoy demo
--format json`` prints). A file cut short (a recorder killed) is read as far as it reached the disk.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from convoy.shore.recording import Recording, read_recording
from convoy.shore.report import DEFAULT_WARMUP_S, report


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the plots and summary.json")
    p.add_argument(
        "--warmup",
        type=float,
        default=DEFAULT_WARMUP_S,
        help="seconds at the start left out of the summary (as convoy demo)",
    )


def read(file: str) -> Recording:
    """Read a recording, saying on stderr how much of it there is (and that it was recovered)."""
    rec = read_recording(Path(file))
    print(rec.describe(), file=sys.stderr, flush=True)
    return rec


def run(args: argparse.Namespace) -> int:
    result = report(read(args.file), args.out, args.warmup)
    print(json.dumps({k: v for k, v in result.items() if k != "channels"}))
    return 0
