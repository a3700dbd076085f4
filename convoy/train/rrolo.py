"""Training RROLO on ReducedYOLO features of labelled sequences (paper §IV-C).

Features are computed once per frame with a fixed ReducedYOLO (its ``.pt`` digest is stored in the
RROLO weights, so the detector can refuse a mismatched pair; kept on disk by :func:`cached_features`
so that the six configurations of Table I compute them once), then windows of ``n`` frames are fed
many-to-one (the label is the last frame's box). Adam (lr 1e-4, batch 16) as the authors; the
best epoch on held-out sequences (score ``recall × IoU`` at the P ≥ 0.95 threshold) is kept.
What it has to beat, ReducedYOLO's own most confident box on the same held-out frames, is scored
first and kept beside it (``meta["val_reduced_yolo"]``).
"""

from __future__ import annotations

import hashlib
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from convoy.data.sample import DatasetError, Sample, load_image
from convoy.eval.metrics import FrameOutcome, evaluate
from convoy.files import atomic_path
from convoy.perception.detector import create
from convoy.perception.models.rrolo import FEATURES, RROLO, frame_features, rrolo_loss, save_rrolo, windows
from convoy.perception.models.weights import file_digest
from convoy.perception.settings import DetectorSettings
from convoy.types import Box, Detection


@dataclass(frozen=True)
class RROLOSettings:
    steps: int = 3  # n, frames per window
    layers: int = 1  # z, stacked LSTM layers
    epochs: int = 10
    batch: int = 16
    lr: float = 1e-4
    seed: int = 0
    val_fraction: float = 0.15
    threads: int = 1
    stride: int = 1  # train on the windows ending at every stride-th frame (validation: every frame)
    residual: bool = False  # predict a correction to ReducedYOLO's latest box (not the paper's network)


def features_key(samples: Sequence[Sample], weights: Path) -> str:
    """What the features of ``samples`` depend on: the ReducedYOLO file's digest, each frame's image
    file (path, size, mtime) and its label."""
    h = hashlib.sha256(file_digest(weights).encode())
    for s in samples:
        st = s.image.stat()
        h.update(f"{s.image}|{st.st_size}|{st.st_mtime_ns}|{s.sequence}|{s.frame}|{s.truth}\n".encode())
    return h.hexdigest()[:20]


def cached_features(
    samples: Sequence[Sample], weights: Path, cache: Path | None, threads: int = 1
) -> dict[str, dict[str, np.ndarray]]:
    """:func:`extract_features`, kept in ``cache/features-<key>.npz`` so the next run on the same
    frames and ReducedYOLO (another n or z) reads them instead (``cache`` None: always computed)."""
    if cache is None:
        return extract_features(samples, weights, threads)
    path = cache / f"features-{features_key(samples, weights)}.npz"
    if path.is_file():
        with np.load(path) as z:
            names = sorted({k.rsplit("/", 1)[0] for k in z.files})
            return {n: {f: z[f"{n}/{f}"] for f in ("features", "boxes", "present")} for n in names}
    seqs = extract_features(samples, weights, threads)
    cache.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **{f"{n}/{f}": v for n, d in seqs.items() for f, v in d.items()})
    return seqs


def extract_features(samples: Sequence[Sample], weights: Path, threads: int = 1) -> dict[str, dict[str, np.ndarray]]:
    """Per sequence: ``features`` (T, 1086), ``boxes`` (T, 4) and ``present`` (T,) from ReducedYOLO at ``weights``."""
    seqs: dict[str, list[Sample]] = {}
    for s in samples:
        if not s.sequence:
            raise DatasetError(f"{s.image}: RROLO trains on sequences; this dataset has none (use first-person data)")
        seqs.setdefault(s.sequence, []).append(s)
    det = create(
        DetectorSettings(name="reduced_yolo", weights=str(weights), backend="onnx", threads=threads, confidence=0.0),
        Path.cwd(),
    )
    out = {}
    for name, items in seqs.items():
        items = sorted(items, key=lambda s: s.frame)
        feats, boxes, present = [], [], []
        for s in items:
            raw = det.infer([load_image(s.image)])[0]
            feats.append(frame_features(raw, det.decode(raw, 0.0)))
            t = s.truth
            boxes.append([t.cx, t.cy, t.w, t.h] if t else [0.0] * 4)
            present.append(1.0 if t else 0.0)
        out[name] = {
            "features": np.stack(feats),
            "boxes": np.asarray(boxes, np.float32),
            "present": np.asarray(present, np.float32),
        }
    return out


def _dataset(
    seqs: dict[str, dict[str, np.ndarray]], names: Sequence[str], n: int, stride: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.concatenate([windows(seqs[k]["features"], n)[::stride] for k in names])
    y = np.concatenate([seqs[k]["boxes"][::stride] for k in names])
    p = np.concatenate([seqs[k]["present"][::stride] for k in names])
    return x, y, p


def _frames(pred: np.ndarray, y: np.ndarray, p: np.ndarray) -> list[FrameOutcome]:
    frames = []
    for out, box, pres in zip(pred, y, p, strict=True):
        truth = Box(*(float(v) for v in box)) if pres else None
        b = Box(*(float(v) for v in out[:4])).clipped()
        det = Detection(b, float(out[4])) if b.w > 0 and b.h > 0 else None
        frames.append((truth, det))
    return frames


def train_rrolo(
    rs: RROLOSettings,
    samples: Sequence[Sample],
    features_from: Path,
    out: Path,
    *,
    cache: Path | None = None,
    log: Callable[[str], None] = lambda m: print(m, file=sys.stderr, flush=True),
    clock: Callable[[], float] = time.monotonic,
) -> dict[str, Any]:
    """Train RROLO z=``layers``, n=``steps`` on the sequences of ``samples``; the best epoch goes to ``out``."""
    torch.set_num_threads(rs.threads)
    t0 = clock()
    if rs.stride < 1:
        raise ValueError(f"rrolo: stride must be ≥ 1, got {rs.stride}")
    seqs = cached_features(samples, features_from, cache, rs.threads)
    names = sorted(seqs)
    rng = np.random.default_rng([rs.seed, 5])
    order = [names[i] for i in rng.permutation(len(names))]
    n_val = max(1, round(rs.val_fraction * len(names))) if len(names) > 1 else 0
    val_names, train_names = order[:n_val], order[n_val:]
    x, y, p = _dataset(seqs, train_names, rs.steps, rs.stride)
    xv, yv, pv = _dataset(seqs, val_names, rs.steps) if val_names else (x, y, p)
    log(
        f"train rrolo n={rs.steps} z={rs.layers}: {len(x)} windows from {len(train_names)} sequences, "
        f"{len(xv)} validation windows; features in {clock() - t0:.0f} s"
    )
    # what RROLO has to beat: ReducedYOLO's own most confident box of each validation frame
    base = evaluate(_frames(xv[:, -1, FEATURES + 1 :], yv, pv)).as_dict()
    log(
        "ReducedYOLO alone on the validation windows: "
        + " ".join(f"{k}={round(base[k], 4)}" for k in ("precision", "recall", "iou", "lfr", "threshold"))
    )
    torch.manual_seed(rs.seed)
    model = RROLO(layers=rs.layers, residual=rs.residual)
    model.set_input_scaling(np.concatenate([seqs[k]["features"] for k in train_names]))
    opt = torch.optim.Adam(model.parameters(), lr=rs.lr)
    xt, yt, pt = torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(p)
    best, best_epoch, history = -math.inf, 0, []
    sha = file_digest(features_from)
    for epoch in range(1, rs.epochs + 1):
        model.train()
        perm = np.random.default_rng([rs.seed, epoch]).permutation(len(x))
        losses = []
        for k in range(0, len(perm), rs.batch):
            idx = torch.from_numpy(perm[k : k + rs.batch])
            loss = rrolo_loss(model(xt[idx]), yt[idx], pt[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        model.eval()
        with torch.inference_mode():
            pred = torch.cat([model(torch.from_numpy(xv[i : i + 256])) for i in range(0, len(xv), 256)]).numpy()
        scores = evaluate(_frames(pred, yv, pv)).as_dict()
        score = scores["recall"] * scores["iou"]
        row = {
            "epoch": epoch,
            "loss": round(float(np.mean(losses)), 4),
            "score": round(score, 4),
            **{k: round(scores[k], 4) for k in ("precision", "recall", "iou", "lfr", "threshold")},
        }
        history.append(row)
        improved = score > best
        if improved:
            best, best_epoch = score, epoch
            save_rrolo(
                out,
                model,
                rs.steps,
                sha,
                {
                    "trained": {
                        **asdict(rs),
                        "features_from": str(features_from),
                        "train_sequences": len(train_names),
                        "val_sequences": len(val_names),
                    },
                    "epoch": epoch,
                    "val": scores,
                    "val_reduced_yolo": base,
                    "threshold": scores["threshold"],
                    "train_seconds": round(clock() - t0, 1),
                },
            )
        log(" ".join(f"{k}={v}" for k, v in row.items()) + (" *best" if improved else ""))
    return {
        "best_epoch": best_epoch,
        "best_score": best,
        "history": history,
        "out": str(out),
        "train_seconds": round(clock() - t0, 1),
    }
