"""``convoy compare``: the paper's comparison (Table I) over the accuracy protocol, in one command.

Every row (``--row``, repeatable; default the paper's rows) is scored on the multi-seed first-person
protocol of ``convoy bench accuracy``, alone and with the Kalman tracker behind it. Each finished row
is appended to ``OUT/rows.jsonl`` with its pooled frames in ``OUT/frames-<row>-<key>.npz``, so the
same command after an interruption scores only the rows that are missing; a row is kept only while
the code, the weights it loads and the protocol's arguments are the same, and a row that was an
error is tried again. At the end: ``OUT/table.md``
(Table I beside the paper's), ``OUT/compare.json``, ``OUT/pr-curves.png``,
``OUT/confidence-iou.png`` and the speed table (batch 1, one thread, ONNX Runtime and torch, with the
ReducedYOLO/TinyYOLOv2 ratio). A row whose weights are missing or do not fit is an error naming
the file, the other rows are still produced, and the command exits 1.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

from convoy.bench.accuracy import add_scoring_rules, check_protocol_args, scoring_rules, seed_list
from convoy.bench.compare import (
    load_frames,
    markdown,
    paper_rows,
    parse_row,
    save_confidence_iou,
    save_frames,
    save_pr_curves,
    score_row,
)
from convoy.bench.detect import speed_rows
from convoy.eval.protocol import TEST_SEEDS, VALIDATION_SEED
from convoy.eval.provenance import code_digest, weights_digest
from convoy.files import read_records
from convoy.perception.models import MODELS
from convoy.perception.settings import DetectorSettings
from convoy.settings import ConfigError, UsageError, usage_errors


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--row",
        action="append",
        default=[],
        metavar="LABEL[:WEIGHTS]",
        help="a row: a detector name, rrolo-nN-zZ or rrolo-res-nN-zZ (the residual variant), with its weights (default WEIGHTS_DIR/LABEL.pt); "
        "repeatable; default every row of the paper's Table I",
    )
    p.add_argument("--weights-dir", type=Path, default=Path("runs/weights"), help="where trained weights are")
    p.add_argument("--seeds", type=seed_list, default=list(TEST_SEEDS), help="test seeds, A-B or a,b,c")
    p.add_argument("--threshold-seed", type=int, default=VALIDATION_SEED)
    p.add_argument("--count", type=int, default=1500, help="frames per set (sequences of 150)")
    p.add_argument("--tracker", choices=("kalman", "hold", "none"), default="kalman", help="also score through it")
    p.add_argument("--cache", type=Path, default=Path("runs/protocol"), help="where the rendered sets are kept")
    add_scoring_rules(p)
    p.add_argument("--speed-seconds", type=float, default=2.0, help="time budget per speed row (0: no speed table)")
    p.add_argument("--out", type=Path, required=True, help="results folder (resumed if it holds results)")
    p.add_argument("--format", choices=("markdown", "json"), default="markdown")


def _key(row, args) -> dict:
    """What a row's result depends on: the protocol's arguments, the code and the weights it loads."""
    settings = DetectorSettings(name=row.detector, weights=row.weights)
    return {
        "row": row.label,
        "weights": row.weights,
        "weights_sha256": weights_digest(settings, Path.cwd()),
        "code_sha256": code_digest(),
        "seeds": list(args.seeds),
        "threshold_seed": args.threshold_seed,
        "count": args.count,
        "tracker": args.tracker,
        "dont_care": args.dont_care,
        "robot_free": [str(d) for d in args.robot_free or []],
        "max_fire_rate": args.max_fire_rate,
    }


def _digest(key: dict) -> str:
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def _done(path: Path) -> dict[str, dict]:
    """The scored rows of ``rows.jsonl`` by key digest (a line torn by a kill is cut off)."""
    return {_digest(rec["key"]): rec for rec in read_records(path, "key") if isinstance(rec["key"], dict)}


def run(args: argparse.Namespace) -> int:
    check_protocol_args(args)
    rules = scoring_rules(args)
    if not args.speed_seconds >= 0:
        raise UsageError(f"--speed-seconds must be ≥ 0, got {args.speed_seconds}")
    with usage_errors(ConfigError):
        rows = [parse_row(r, args.weights_dir) for r in args.row] if args.row else paper_rows(args.weights_dir)
    labels = [r.label for r in rows]
    if len(set(labels)) != len(labels):
        raise UsageError(f"--row: each row once, got {labels}")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {args.out}: {exc.strerror or exc}") from None
    log_path = args.out / "rows.jsonl"
    done = _done(log_path)
    t0 = time.monotonic()
    results, curves = [], {}
    say = lambda m: print(f"convoy compare: {m}", file=sys.stderr, flush=True)  # noqa: E731
    for row in rows:
        key = _key(row, args)
        digest = _digest(key)
        frames_path = args.out / f"frames-{row.label}-{digest}.npz"
        rec = done.get(digest)  # only scored rows are written, so an error row is tried again every time
        if rec is not None and frames_path.is_file():
            say(f"{row.label}: done before, kept")
            result = rec["result"]
            curves[row.label] = load_frames(frames_path)
        else:
            say(f"{row.label}: scoring")
            kwargs = {"seeds": args.seeds, "threshold_seed": args.threshold_seed, "count": args.count, **rules}
            tracker = None if args.tracker == "none" else args.tracker
            result, frames = score_row(row, args.cache, tracker=tracker, log=say, **kwargs)
            if "error" not in result:
                save_frames(frames, frames_path)
                with log_path.open("a") as f:
                    f.write(json.dumps({"key": key, "result": result}) + "\n")
            curves[row.label] = frames
        if "error" in result:
            say(f"{row.label}: {result['error']}")
        results.append(result)
    networks = [m for m in MODELS if m in {r.detector for r in rows}]
    speed = speed_rows(networks, ["onnx", "torch"], 1, args.speed_seconds) if args.speed_seconds and networks else []
    table = markdown(results)
    pr = save_pr_curves(curves, args.out / "pr-curves.png")
    ci = save_confidence_iou(curves, args.out / "confidence-iou.png")
    total = {
        "rows": len(results),
        "errors": sum("error" in r for r in results),
        "seeds": list(args.seeds),
        "threshold_seed": args.threshold_seed,
        "frames_per_seed": args.count,
        "wall_s": round(time.monotonic() - t0, 1),
        "pr_curves": str(pr),
        "confidence_iou": str(ci),
    }
    speed_md = ""
    if speed:
        speed_md = "\n\n| network | backend | fps | p50 ms | p99 ms | detect fps | params |\n|" + "---|" * 7 + "\n"
        speed_md += "\n".join(
            f"| {s['model']} | {s['backend']} | {s['fps']:g} | {s['p50_ms']:g} | {s['p99_ms']:g} | {s['detect_fps']:g} "
            f"| {s['params']:,} |"
            for s in speed
        )
        ratio = [f"{s['backend']} {s['speedup_vs_tiny_yolov2']}×" for s in speed if "speedup_vs_tiny_yolov2" in s]
        if ratio:
            speed_md += "\n\nReducedYOLO / TinyYOLOv2 speed: " + ", ".join(ratio) + " (the paper: 14.6×)"
    (args.out / "table.md").write_text(table + speed_md + "\n")
    doc = json.dumps({"summary": total, "rows": results, "speed": speed})
    (args.out / "compare.json").write_text(doc + "\n")
    if args.format == "json":
        print(doc)
    else:
        print(table + speed_md)
        print(f"\n{total['rows']} rows, {total['errors']} errors, {total['wall_s']:.0f} s; {pr}, {ci}")
    return 1 if total["errors"] else 0
