"""Training of the detector networks: one loop for the YOLO and VGG heads, resumable and seeded.

Each epoch: shuffle (a permutation drawn from ``(seed, epoch)``), augment, step the optimiser
(AdamW, linear warm-up then cosine decay), then validate on the held-out images with the paper's
metrics at the paper's threshold. The validation score is ``recall × mean IoU`` at that threshold
(precision ≥ 0.95 when reachable); the best epoch's weights are written to ``out`` (the weights file
a robot TOML names), and the full state (model, optimiser, epoch, RNG, history) to ``checkpoint``
after every epoch, so ``resume=True`` continues a run exactly where it stopped (or extends it: ``epochs`` may grow,
and the learning-rate schedule then stretches to the new total).

Hard-example mining (``hard_from``, ``hard_weight``): before the first epoch a detector (usually the one
being fine-tuned) runs once over the training images, un-augmented, at its stored threshold; the images
it gets wrong (:func:`is_hard`) are drawn ``hard_weight`` times an epoch instead of once. The mined
indices are kept in the checkpoint, so a resumed run draws the same images.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from convoy.data.sample import DatasetError, Sample, load_image
from convoy.eval.metrics import IOU_FAILURE, best_detection, evaluate, outcome
from convoy.files import atomic_path, write_atomic
from convoy.perception.backends import TorchBackend
from convoy.perception.detector import to_blob
from convoy.perception.models import spec
from convoy.perception.models.losses import RegionLoss
from convoy.perception.models.vgg import load_imagenet, vgg_loss
from convoy.perception.models.weights import load_model, save_weights
from convoy.perception.registry import DETECTORS
from convoy.perception.settings import DetectorSettings
from convoy.progress import ProgressBar
from convoy.train.augment import AugmentSettings, augment
from convoy.types import Box, Detection


@dataclass(frozen=True)
class TrainSettings:
    """Everything that determines a training run (recorded in the weights file's metadata)."""

    model: str
    epochs: int = 30
    batch: int = 16
    lr: float = 1e-3
    weight_decay: float = 5e-4
    warmup_steps: int = 100
    seed: int = 0
    val_fraction: float = 0.1
    threads: int = 1
    max_val: int = 1000
    augment: AugmentSettings = field(default_factory=AugmentSettings)
    imagenet: str = ""  # VGG only: a torchvision vgg16 state dict to start from
    init_from: str = ""  # fine-tune: start from these weights (a .pt of the same model) instead of random
    hard_from: str = ""  # mine hard examples with these weights (a .pt of the same model) before the first epoch
    hard_weight: int = 1  # each hard training image is drawn this many times an epoch (1 = no mining)

    def __post_init__(self) -> None:
        for name, value, ok, want in (
            ("epochs", self.epochs, self.epochs >= 1, "≥ 1"),
            ("batch", self.batch, self.batch >= 1, "≥ 1"),
            ("lr", self.lr, self.lr > 0, "> 0"),
            ("val_fraction", self.val_fraction, 0 <= self.val_fraction < 1, "in [0, 1)"),
            ("threads", self.threads, self.threads >= 1, "≥ 1"),
            ("hard_weight", self.hard_weight, self.hard_weight >= 1, "≥ 1"),
            ("hard_from", self.hard_from, self.hard_weight == 1 or bool(self.hard_from), "given with hard_weight > 1"),
        ):
            if not ok:
                raise ValueError(f"train: {name} must be {want}, got {value!r}")


def split(samples: Sequence[Sample], fraction: float, seed: int) -> tuple[list[Sample], list[Sample]]:
    """Deterministic train/validation split; whole sequences go to one side when samples have sequences."""
    rng = np.random.default_rng([seed, 7])
    keys = sorted({s.sequence or f"#{i}" for i, s in enumerate(samples)})
    if fraction <= 0 or len(keys) < 2:
        return list(samples), []
    order = rng.permutation(len(keys))
    n_val = max(1, round(fraction * len(keys)))
    val_keys = {keys[i] for i in order[:n_val]}
    train, val = [], []
    for i, s in enumerate(samples):
        (val if (s.sequence or f"#{i}") in val_keys else train).append(s)
    return train, val


def _batch(
    samples: Sequence[Sample], size: tuple[int, int], rng: np.random.Generator, aug: AugmentSettings
) -> tuple[np.ndarray, list[tuple]]:
    images, boxes = [], []
    for s in samples:
        img, bxs = augment(load_image(s.image), s.boxes, size, rng, aug)
        images.append(img)
        boxes.append(bxs)
    return to_blob(images, size), boxes


def evaluate_model(model: Any, model_name: str, samples: Sequence[Sample], batch: int = 16) -> tuple[dict, list]:
    """The paper's metrics of an in-memory torch model on ``samples`` (no augmentation); (scores, frames).

    ``frames`` holds every sample's (truth, best detection), in order; the scores leave out the frames
    that count in no figure (a detection on a don't-care robot, :func:`~convoy.eval.metrics.outcome`)."""
    det = DETECTORS[model_name].with_backend(
        DetectorSettings(name=model_name, confidence=0.0), TorchBackend(model, torch.get_num_threads())
    )
    frames, counted = [], []
    for i in range(0, len(samples), batch):
        chunk = samples[i : i + batch]
        for s, dets in zip(chunk, det.detect_many([load_image(s.image) for s in chunk]), strict=True):
            frames.append((s.truth, best_detection(dets)))
            if (o := outcome(s.truth, s.dont_care, frames[-1][1])) is not None:
                counted.append(o)
    return evaluate(counted).as_dict(), frames


def is_hard(truth: Box | None, detection: Detection | None, threshold: float) -> bool:
    """A frame the mining detector gets wrong at its threshold: a robot missed or boxed with IoU < 0.5, or a
    robot-free frame it fires on."""
    fired = detection is not None and detection.confidence >= threshold
    if truth is None:
        return fired
    return not fired or truth.iou(detection.box) < IOU_FAILURE


def mine_hard(weights: Path, model_name: str, samples: Sequence[Sample]) -> tuple[list[int], float]:
    """Indices of the ``samples`` that the detector of ``weights`` gets wrong (:func:`is_hard`) at the
    threshold stored with it, and that threshold."""
    miner, meta = load_model(weights, expected=model_name)
    threshold = float(meta.get("threshold", 0.5))
    _, frames = evaluate_model(miner, model_name, samples)
    return [i for i, (truth, det) in enumerate(frames) if is_hard(truth, det, threshold)], threshold


def _lr_at(step: int, total: int, ts: TrainSettings) -> float:
    if step < ts.warmup_steps:
        return ts.lr * (step + 1) / ts.warmup_steps
    progress = (step - ts.warmup_steps) / max(1, total - ts.warmup_steps)
    return ts.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, progress))))


def train(
    ts: TrainSettings,
    samples: Sequence[Sample],
    out: Path,
    checkpoint: Path,
    *,
    val_samples: Sequence[Sample] | None = None,
    resume: bool = False,
    data_desc: str = "",
    log: Callable[[str], None] = lambda m: print(m, file=sys.stderr, flush=True),
    clock: Callable[[], float] = time.monotonic,
) -> dict[str, Any]:
    """Train ``ts.model`` on ``samples``; returns the run summary (history, best epoch, best scores)."""
    torch.set_num_threads(ts.threads)
    sp = spec(ts.model)
    if val_samples is None:
        train_s, val_s = split(samples, ts.val_fraction, ts.seed)
    else:
        train_s, val_s = list(samples), list(val_samples)
    if not train_s:
        raise DatasetError("train: no training images")
    if len(val_s) > ts.max_val:
        idx = np.random.default_rng([ts.seed, 11]).choice(len(val_s), ts.max_val, replace=False)
        val_s = [val_s[i] for i in sorted(idx)]

    torch.manual_seed(ts.seed)
    model = sp.build()
    init = "random (from scratch)"
    if sp.head == "vgg" and ts.imagenet:
        n = load_imagenet(model, Path(ts.imagenet))
        init = f"ImageNet VGG16 convs from {ts.imagenet} ({n} tensors), frozen as the paper says"
    if ts.init_from:
        start, _meta = load_model(Path(ts.init_from), expected=ts.model)
        model.load_state_dict(start.state_dict())
        init = f"fine-tuned from {ts.init_from}"
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=ts.lr, weight_decay=ts.weight_decay)
    region_loss = RegionLoss() if sp.head == "region" else None
    state: dict[str, Any] = {
        "epoch": 0,
        "step": 0,
        "seen": 0,
        "best_score": -math.inf,
        "best_epoch": 0,
        "history": [],
        "train_s": 0.0,
        "hard": [],
    }
    resuming = resume and checkpoint.is_file()
    if ts.hard_weight > 1 and not resuming:
        t0 = clock()
        state["hard"], threshold = mine_hard(Path(ts.hard_from), ts.model, train_s)
        log(
            f"mined {len(state['hard'])} hard of {len(train_s)} training images with {ts.hard_from} "
            f"at its threshold {threshold:.4f} in {clock() - t0:.0f} s; each drawn {ts.hard_weight}× an epoch"
        )
    if resuming:
        ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
        # checkpoints from before a setting existed used its default
        old, new = {**asdict(TrainSettings(model=ts.model)), **(ck.get("settings") or {})}, asdict(ts)
        old.pop("epochs", None)
        new.pop("epochs", None)
        if isinstance(old.get("augment"), dict):
            old["augment"] = {**asdict(AugmentSettings()), **old["augment"]}
        if old != new:
            diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise ValueError(
                f"{checkpoint}: was made with other settings ({', '.join(diff)} differ); start afresh or pass the same ones"
            )
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        torch.set_rng_state(ck["torch_rng"])
        state = {"hard": [], **ck["state"]}
        log(f"resumed {checkpoint} after epoch {state['epoch']}")
    pool = np.concatenate([np.arange(len(train_s)), np.repeat(np.asarray(state["hard"], int), ts.hard_weight - 1)])
    steps_per_epoch = math.ceil(len(pool) / ts.batch)
    total_steps = steps_per_epoch * ts.epochs

    log(
        f"train {ts.model}: {len(train_s)} train / {len(val_s)} val images, {ts.epochs} epochs × {steps_per_epoch} steps, init {init}"
    )
    for epoch in range(state["epoch"] + 1, ts.epochs + 1):
        t0 = clock()
        model.train()
        rng = np.random.default_rng([ts.seed, epoch])
        order = pool[rng.permutation(len(pool))]
        bar = ProgressBar(steps_per_epoch, f"epoch {epoch}/{ts.epochs}")
        losses = []
        for k in range(steps_per_epoch):
            chunk = [train_s[i] for i in order[k * ts.batch : (k + 1) * ts.batch]]
            x, boxes = _batch(chunk, sp.input_size, rng, ts.augment)
            for g in opt.param_groups:
                g["lr"] = _lr_at(state["step"], total_steps, ts)
            pred = model(torch.from_numpy(x))
            if region_loss is not None:
                kmax = max(1, max(len(b) for b in boxes))
                bt = torch.zeros(len(chunk), kmax, 4)
                counts = torch.zeros(len(chunk), dtype=torch.long)
                for i, bxs in enumerate(boxes):
                    counts[i] = len(bxs)
                    for j, b in enumerate(bxs):
                        bt[i, j] = torch.tensor([b.cx, b.cy, b.w, b.h])
                loss, _ = region_loss(pred, bt, counts, state["seen"])
            else:
                truth = [max(b, key=lambda q: q.area) if b else None for b in boxes]
                target = torch.tensor([[t.cx - t.w / 2, t.cy - t.h / 2, t.w, t.h] if t else [0.0] * 4 for t in truth])
                present = torch.tensor([1.0 if t else 0.0 for t in truth])
                loss = vgg_loss(pred, target, present) + model.regularisation()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 10.0)
            opt.step()
            state["step"] += 1
            state["seen"] += len(chunk)
            losses.append(float(loss.detach()))
            bar.advance(f"loss {np.mean(losses[-20:]):.3f}")
        bar.close()
        train_loss = float(np.mean(losses))
        scores, _ = evaluate_model(model, ts.model, val_s) if val_s else ({}, [])
        score = scores.get("recall", 0.0) * scores.get("iou", 0.0) if val_s else -train_loss
        elapsed = clock() - t0
        state["train_s"] += elapsed
        state["epoch"] = epoch
        row = {
            "epoch": epoch,
            "loss": round(train_loss, 5),
            "score": round(score, 5),
            "seconds": round(elapsed, 1),
            **{k: round(scores[k], 4) for k in ("precision", "recall", "iou", "lfr", "threshold") if k in scores},
        }
        state["history"].append(row)
        improved = score > state["best_score"]
        if improved:
            state["best_score"], state["best_epoch"] = score, epoch
            meta = {
                "trained": {
                    **asdict(ts),
                    "data": data_desc,
                    "train_images": len(train_s),
                    "hard_images": len(state["hard"]),
                    "val_images": len(val_s),
                    "init": init,
                },
                "epoch": epoch,
                "val": scores,
                "threshold": scores.get("threshold", 0.5),
                "train_seconds": round(state["train_s"], 1),
            }
            save_weights(out, ts.model, model, meta)
        with atomic_path(checkpoint) as tmp:
            torch.save(
                {
                    "settings": asdict(ts),
                    "model": model.state_dict(),
                    "optimizer": opt.state_dict(),
                    "torch_rng": torch.get_rng_state(),
                    "state": state,
                },
                tmp,
            )
        write_atomic(checkpoint.parent / "history.json", json.dumps(state["history"], indent=1))
        log(
            f"epoch {epoch}/{ts.epochs} loss {train_loss:.4f} val "
            + " ".join(f"{k}={v}" for k, v in row.items() if k not in ("epoch", "loss"))
            + (" *best" if improved else "")
        )
    return {
        "best_epoch": state["best_epoch"],
        "best_score": state["best_score"],
        "history": state["history"],
        "out": str(out),
        "train_seconds": round(state["train_s"], 1),
    }
