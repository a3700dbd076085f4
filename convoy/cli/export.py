"""``convoy export``: write a detector's ONNX model from its .pt weights and check it against PyTorch."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from convoy.perception.backends import OnnxBackend, TorchBackend, export_for
from convoy.perception.models import MODELS, spec
from convoy.perception.models.weights import load_model
from convoy.settings import usage_errors


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", required=True, choices=sorted(MODELS))
    p.add_argument("--weights", required=True, type=Path, help=".pt weights written by `convoy train`")
    p.add_argument("--onnx", required=True, type=Path, help="ONNX file to write")
    p.add_argument(
        "--tolerance", type=float, default=1e-4, help="largest allowed |torch − onnxruntime| on the raw outputs"
    )


def run(args: argparse.Namespace) -> int:
    with usage_errors(ValueError):
        model, _ = load_model(args.weights, expected=args.model)
        path = export_for(args.weights, args.model, args.onnx)
        w, h = spec(args.model).input_size
        x = np.random.default_rng(0).random((2, 3, h, w), dtype=np.float32)
        diff = float(np.abs(TorchBackend(model, 1).run(x) - OnnxBackend(path, 1).run(x)).max())
    print(json.dumps({"model": args.model, "onnx": str(path), "max_abs_diff": diff, "tolerance": args.tolerance}))
    if diff > args.tolerance:
        print(f"convoy export: ONNX output differs from torch by {diff:.2e} > {args.tolerance:.0e}", file=sys.stderr)
        return 1
    return 0
