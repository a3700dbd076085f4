"""Detector speed: every network on every backend at batch 1 (frames per second, p50/p99 latency).

Each row times the network on one preprocessed 416×416 (or 224×224) input, the figure the paper's
FPS column compares, and separately the whole ``Detector.detect`` call on a 320×240 camera image
(resize, network, decoding; ``detect_fps``). Networks are freshly initialised (speed does not depend
on the weights), so the bench runs without trained weights files. Not a test: it prints figures.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from convoy.bench.stats import percentile
from convoy.perception.backends import OnnxBackend, TorchBackend, export_onnx
from convoy.perception.models import MODELS, spec
from convoy.perception.registry import DETECTORS as _REGISTRY
from convoy.perception.settings import DetectorSettings


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS), metavar="MODEL")
    p.add_argument("--backends", nargs="+", default=["onnx", "torch"], choices=["onnx", "torch"])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seconds", type=float, default=2.0, help="time budget per row (at least --min-runs runs)")
    p.add_argument("--min-runs", type=int, default=5)


def _time(
    fn: Callable[[], Any], seconds: float, min_runs: int, clock: Callable[[], float] = time.perf_counter
) -> np.ndarray:
    for _ in range(max(3, min_runs)):  # oneDNN and ORT build their kernels on the first calls
        fn()
    out = []
    start = clock()
    while len(out) < min_runs or clock() - start < seconds:
        t0 = clock()
        fn()
        out.append(clock() - t0)
        if len(out) >= 100000:
            break
    return np.asarray(out)


def run(args: argparse.Namespace) -> list[dict]:
    return speed_rows(args.models, args.backends, args.threads, args.seconds, args.min_runs)


def speed_rows(
    models: Sequence[str], backends: Sequence[str], threads: int = 1, seconds: float = 2.0, min_runs: int = 5
) -> list[dict]:
    """One row per network and backend (see the module docstring); ReducedYOLO's rows carry
    ``speedup_vs_tiny_yolov2`` when TinyYOLOv2 was timed on the same backend."""
    import torch

    torch.set_num_threads(threads)
    rows = []
    camera = np.random.default_rng(0).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    with tempfile.TemporaryDirectory() as tmp:
        for name in models:
            sp = spec(name)
            torch.manual_seed(0)
            model = sp.build().eval()
            w, h = sp.input_size
            x = np.random.default_rng(1).random((1, 3, h, w), dtype=np.float32)
            for backend in backends:
                if backend == "onnx":
                    engine: Any = OnnxBackend(export_onnx(model, sp.input_size, Path(tmp) / f"{name}.onnx"), threads)
                else:
                    engine = TorchBackend(model, threads)
                times = _time(lambda e=engine, x=x: e.run(x), seconds, min_runs)
                settings = DetectorSettings(name=name, backend=backend, threads=threads)
                det = _REGISTRY[name].with_backend(settings, engine)  # type: ignore[attr-defined]
                dtimes = _time(lambda d=det: d.detect(camera, 0.0), seconds / 2, min_runs)
                rows.append(
                    {
                        "model": name,
                        "backend": backend,
                        "threads": threads,
                        "input": f"{w}x{h}",
                        "fps": round(float(1.0 / times.mean()), 2),
                        "p50_ms": round(percentile(times, 50) * 1e3, 3),
                        "p99_ms": round(percentile(times, 99) * 1e3, 3),
                        "runs": int(times.size),
                        "detect_fps": round(float(1.0 / dtimes.mean()), 2),
                        "params": int(sum(p.numel() for p in model.parameters())),
                    }
                )
    by = {(r["model"], r["backend"]): r for r in rows}
    for b in backends:
        if ("reduced_yolo", b) in by and ("tiny_yolov2", b) in by:
            by[("reduced_yolo", b)]["speedup_vs_tiny_yolov2"] = round(
                by[("reduced_yolo", b)]["fps"] / by[("tiny_yolov2", b)]["fps"], 1
            )
    return rows
