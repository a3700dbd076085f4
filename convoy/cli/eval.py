"""``convoy eval``: the paper's metrics of one or more detectors on a labelled dataset (JSON or a markdown table)."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "score detectors on a labelled dataset: accuracy, precision, recall, IoU, LFR, FPS at the P≥0.95 threshold"

KEYS = ("accuracy", "precision", "recall", "iou", "lfr", "fps", "threshold")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--detector", required=True, action="append", help="registry name (repeat to compare several)")
    p.add_argument("--weights", type=Path, action="append", default=None,
                   help="weights file per --detector, in the same order (default: the shipped ones)")
    p.add_argument("--backend", choices=("onnx", "torch"), default="onnx")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--data", required=True, type=Path, help="labelled dataset (any format convoy.data reads)")
    p.add_argument("--threshold", type=float, default=None, help="score at this confidence instead of the PR-curve choice")
    p.add_argument("--fps", type=float, default=15.0, help="frame rate of the sequences (timestamps for temporal detectors)")
    p.add_argument("--limit", type=int, default=0, help="score only the first N images")
    p.add_argument("--pr-curve", type=Path, default=None, help="write the precision-recall curve(s) here (PNG; one per detector)")
    p.add_argument("--format", choices=("json", "markdown"), default="markdown")


def markdown(rows: list[dict]) -> str:
    head = "| detector | ACC | IOU | P | R | FPS | LFR | threshold | frames |"
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        lines.append(
            f"| {r['detector']} | {r['accuracy']:.2f} | {r['iou']:.2f} | {r['precision']:.2f} | {r['recall']:.2f} | "
            f"{r['fps']:.1f} | {100 * r['lfr']:.0f}% | {r['threshold']:.3f}{'' if r['precision_met'] else ' (P<0.95)'} | {r['frames']} |"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import json
    import sys

    from convoy.data.reader import read_dataset
    from convoy.data.sample import DatasetError
    from convoy.eval.detection import run_detector, score_run
    from convoy.eval.metrics import save_pr_curve
    from convoy.perception.detector import create
    from convoy.perception.settings import DetectorSettings

    weights = args.weights or []
    if weights and len(weights) != len(args.detector):
        print(f"convoy eval: give one --weights per --detector ({len(args.detector)}), got {len(weights)}", file=sys.stderr)
        return 2
    try:
        samples = read_dataset(args.data)
    except DatasetError as exc:
        print(f"convoy eval: {exc}", file=sys.stderr)
        return 2
    if args.limit:
        samples = samples[: args.limit]
    rows = []
    for i, name in enumerate(args.detector):
        settings = DetectorSettings(name=name, weights=str(weights[i]) if weights else "", backend=args.backend,
                                    threads=args.threads, confidence=0.0)
        try:
            det = create(settings, Path.cwd())
            run_ = run_detector(det, samples, fps=args.fps)
        except (ValueError, DatasetError) as exc:
            print(f"convoy eval: {exc}", file=sys.stderr)
            return 2
        scores, row = score_run(run_, args.threshold)
        row = {"detector": name, "backend": args.backend, "data": str(args.data), **row}
        rows.append(row)
        if args.pr_curve:
            path = args.pr_curve if len(args.detector) == 1 else args.pr_curve.with_name(f"{args.pr_curve.stem}-{name}{args.pr_curve.suffix}")
            save_pr_curve(run_.frames, path, f"{name} on {args.data.name}", dataclasses.replace(scores))
    if args.format == "json":
        print(json.dumps(rows[0] if len(rows) == 1 else rows))
    else:
        print(markdown(rows))
    return 0
