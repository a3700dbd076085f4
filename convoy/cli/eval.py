"""``convoy eval``: the paper's metrics of one or more detectors on a labelled dataset (JSON or a markdown table)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from convoy.bench.accuracy import add_scoring_rules, precision_floor, scoring_rules
from convoy.data.reader import add_data_argument, read_dataset
from convoy.data.sample import DatasetError
from convoy.eval.detection import (
    apply_dont_care,
    breakdown,
    in_time_order,
    robot_free_floor,
    run_detector,
    score_run,
    tracker_factory,
)
from convoy.eval.metrics import MIN_PRECISION, save_pr_curve, scores_at
from convoy.perception.backends import export_for
from convoy.perception.detector import create
from convoy.perception.models.weights import store_threshold
from convoy.perception.registry import DETECTORS, TRACKERS
from convoy.perception.settings import DetectorSettings
from convoy.settings import UsageError, usage_errors


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--detector",
        required=True,
        action="append",
        choices=list(DETECTORS),
        help="registry name (repeat to compare several)",
    )
    p.add_argument(
        "--weights",
        type=Path,
        action="append",
        default=None,
        help="weights file per --detector, in the same order (default: the shipped ones)",
    )
    p.add_argument("--backend", choices=("onnx", "torch"), default="onnx")
    p.add_argument("--threads", type=int, default=1)
    add_data_argument(p, "labelled dataset, several scored as one")
    p.add_argument(
        "--threshold", type=float, default=None, help="score at this confidence instead of the PR-curve choice"
    )
    p.add_argument(
        "--min-precision",
        type=precision_floor,
        default=MIN_PRECISION,
        help="the PR-curve threshold's precision floor (default 0.95, the paper's rule)",
    )
    add_scoring_rules(p)
    p.add_argument(
        "--fps", type=float, default=15.0, help="frame rate of the sequences (timestamps for temporal detectors)"
    )
    p.add_argument("--limit", type=int, default=0, help="score only the first N images")
    p.add_argument("--every", type=int, default=1, help="score every K-th image only (breaks sequences)")
    p.add_argument(
        "--pr-curve", type=Path, default=None, help="write the precision-recall curve(s) here (PNG; one per detector)"
    )
    p.add_argument(
        "--breakdown",
        action="store_true",
        help="also score per water/background/appearance (from a generated set's manifest) and per box area",
    )
    p.add_argument(
        "--frames",
        action="store_true",
        help="also list every frame: truth, best detection, IoU (JSON: a 'frames' list)",
    )
    p.add_argument(
        "--store-threshold",
        action="store_true",
        help="write the chosen threshold into the --weights file as its default confidence floor "
        "(one network detector; its ONNX export beside it is redone)",
    )
    p.add_argument(
        "--tracker",
        choices=("none", *TRACKERS),
        default="none",
        help="score the detector's boxes through this box tracker, sequence by sequence in time order "
        "(none: the detector alone)",
    )
    p.add_argument("--format", choices=("json", "markdown"), default="markdown")


def markdown(rows: list[dict]) -> str:
    head = "| detector | tracker | ACC | IOU | P | R | FPS | LFR | threshold | frames |"
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        lines.append(
            f"| {r['detector']} | {r.get('tracker', 'none')} | {r['accuracy']:.2f} | {r['iou']:.2f} | {r['precision']:.2f} | {r['recall']:.2f} | "
            f"{r['fps']:.1f} | {100 * r['lfr']:.0f}% | {r['threshold']:.3f}{'' if r['precision_met'] else ' (P below the floor)'} | {r['frames']} |"
        )
    return "\n".join(lines)


def _conditions(path: Path) -> dict:
    manifest = path / "manifest.json"
    try:
        return json.loads(manifest.read_text()).get("sequence_conditions", {}) if manifest.is_file() else {}
    except (OSError, ValueError):
        return {}


def _data_desc(paths: list[Path]) -> str:
    return " ".join(str(p) for p in paths)


def _frame_row(sample, truth, pred) -> dict:
    def box(b):
        return None if b is None else [round(v, 4) for v in (b.cx, b.cy, b.w, b.h)]

    return {
        "image": str(sample.image),
        "truth": box(truth),
        "best": box(pred.box) if pred else None,
        "confidence": round(pred.confidence, 4) if pred else None,
        "iou": round(truth.iou(pred.box), 4) if pred is not None and truth is not None else None,
    }


def _bound_false_alarms(args: argparse.Namespace, run_, bound: tuple, scores) -> tuple:
    """The scores at the threshold raised (unless one was given) to the robot-free ``bound``
    (:func:`~convoy.eval.detection.robot_free_floor`), and what the robot-free frames did."""
    floor, allowed, free = bound
    if args.threshold is None and floor > scores.threshold:
        at = scores_at(run_.frames, floor)
        scores = replace(at, precision_met=at.precision >= args.min_precision)
    fired = sum(1 for _, pred in free.frames if pred is not None and pred.confidence >= scores.threshold)
    return scores, {
        "sets": _data_desc(args.robot_free),
        "frames": len(free.frames),
        "fired": fired,
        "allowed": allowed,
        "threshold": round(floor, 4),
    }


def _store(args: argparse.Namespace, pt: Path, row: dict) -> None:
    """Record ``row``'s threshold in the weights file and re-export its ONNX beside it."""
    rule = (
        "given by --threshold"
        if args.threshold is not None
        else f"best recall with precision ≥ {args.min_precision:g} (PR curve)"
    )
    if args.threshold is None and "robot_free" in row:
        rf = row["robot_free"]
        rule += f", raised until at most {rf['allowed']} of {rf['frames']} robot-free frames fire ({rf['sets']})"
    store_threshold(
        pt,
        float(row["threshold"]),
        {
            "data": _data_desc(args.data),
            "rule": rule,
            "frames": row["frames"],
            **{k: round(float(row[k]), 4) for k in ("precision", "recall", "iou", "lfr")},
        },
    )
    onnx = export_for(pt, args.detector[0], pt.with_suffix(".onnx"))
    print(f"convoy eval: stored threshold {row['threshold']:.4f} in {pt} (ONNX re-exported: {onnx})", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    weights = args.weights or []
    if weights and len(weights) != len(args.detector):
        raise UsageError(f"give one --weights per --detector ({len(args.detector)}), got {len(weights)}")
    if args.store_threshold and (len(args.detector) != 1 or not weights or weights[0].suffix != ".pt"):
        raise UsageError("--store-threshold needs one --detector and its --weights .pt file")
    rules = scoring_rules(args)
    with usage_errors(DatasetError):
        samples = apply_dont_care(in_time_order([s for d in args.data for s in read_dataset(d)]), args.dont_care)
    if args.every > 1:
        samples = samples[:: args.every]
    if args.limit:
        samples = samples[: args.limit]
    rows = []
    for i, name in enumerate(args.detector):
        settings = DetectorSettings(
            name=name,
            weights=str(weights[i]) if weights else "",
            backend=args.backend,
            threads=args.threads,
            confidence=0.0,
        )
        with usage_errors(ValueError):
            det = create(settings, Path.cwd())
            run_ = run_detector(det, samples, fps=args.fps, tracker=tracker_factory(args.tracker))
            bound = (
                robot_free_floor(det, rules["robot_free"], args.max_fire_rate, args.fps)
                if rules["robot_free"]
                else None
            )
        scores, row = score_run(run_, args.threshold, args.min_precision)
        if bound is not None:
            scores, row["robot_free"] = _bound_false_alarms(args, run_, bound, scores)
            row.update(scores.as_dict())
        row = {"detector": name, "tracker": args.tracker, "backend": args.backend, "data": _data_desc(args.data), **row}
        if args.breakdown:
            row["breakdown"] = breakdown(
                run_.samples(samples),
                run_.frames,
                scores.threshold,
                {k: v for d in args.data for k, v in _conditions(d).items()},
            )
        if args.frames:
            row["frames_detail"] = [
                _frame_row(s, truth, pred) for s, (truth, pred) in zip(run_.samples(samples), run_.frames, strict=True)
            ]
        rows.append(row)
        if args.pr_curve:
            path = (
                args.pr_curve
                if len(args.detector) == 1
                else args.pr_curve.with_name(f"{args.pr_curve.stem}-{name}{args.pr_curve.suffix}")
            )
            save_pr_curve(run_.frames, path, f"{name} on {' + '.join(d.name for d in args.data)}", scores)
    if args.store_threshold:
        with usage_errors(ValueError, OSError):
            _store(args, weights[0], rows[0])
    if args.format == "json":
        print(json.dumps(rows[0] if len(rows) == 1 else rows))
    else:
        print(markdown(rows))
        for r in rows:
            for group, g in r.get("breakdown", {}).items():
                print(
                    f"{r['detector']}  {group:24s} frames={g['frames']:5d}  P={g['precision']:.3f}  R={g['recall']:.3f}  "
                    f"IoU={g['iou']:.3f}  LFR={g['lfr']:.2f}  fp={g['fp']}  fn={g['fn']}"
                )
            for f in r.get("frames_detail", []):
                print(
                    f"{r['detector']}  {f['image']}  truth={f['truth']}  best={f['best']}  conf={f['confidence']}  iou={f['iou']}"
                )
    return 0
