"""``convoy train``: train a detector network on a labelled dataset (any format ``convoy.data`` reads)."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

from convoy.data.reader import add_data_argument, read_dataset
from convoy.perception.models import MODELS, spec
from convoy.settings import usage_errors
from convoy.train.augment import AugmentSettings
from convoy.train.mdpm import fit_mdpm
from convoy.train.rrolo import RROLOSettings, train_rrolo
from convoy.train.trainer import TrainSettings, train


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--model",
        required=True,
        choices=[*sorted(MODELS), "rrolo", "mdpm"],
        help="network to train (mdpm: fit its colour pre-filter and amplitude threshold, convoy.train.mdpm)",
    )
    add_data_argument(p, "training dataset")
    p.add_argument(
        "--val", type=Path, default=None, help="validation dataset (default: hold out --val-fraction of --data)"
    )
    p.add_argument("--val-fraction", type=float, default=0.1)
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--batch", type=int, default=0, help="images per step (default 16 for YOLO, 8 for VGG)")
    p.add_argument("--lr", type=float, default=0.0, help="peak learning rate (default 1e-3 YOLO, 1e-4 VGG)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--limit",
        type=int,
        default=0,
        help="use at most this many training images (a budget), 0 = all (mdpm: colour-model frames, default 1500)",
    )
    p.add_argument(
        "--sequences", type=int, default=12, help="mdpm: training sequences its amplitude threshold is chosen on"
    )
    p.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="torch threads (default: all cores)")
    p.add_argument("--imagenet", type=Path, default=None, help="VGG: torchvision vgg16 state dict to start from")
    p.add_argument("--init", type=Path, default=None, help="fine-tune: start from these weights of the same model")
    p.add_argument(
        "--hard-from",
        type=Path,
        default=None,
        help="mine hard examples with these weights (usually --init's) before the first epoch",
    )
    p.add_argument(
        "--hard-weight",
        type=int,
        default=1,
        help="draw each mined image this many times an epoch (default 1: no mining; needs --hard-from)",
    )
    p.add_argument(
        "--features-from",
        type=Path,
        default=Path("robots/weights/reduced_yolo.pt"),
        help="rrolo: the ReducedYOLO weights whose features it learns from",
    )
    p.add_argument("--steps", type=int, default=3, help="rrolo: frames per window (n)")
    p.add_argument("--layers", type=int, default=1, help="rrolo: stacked LSTM layers (z)")
    p.add_argument(
        "--residual",
        action="store_true",
        help="rrolo: predict a correction to ReducedYOLO's latest box instead of the box itself (not the paper's head)",
    )
    p.add_argument(
        "--stride", type=int, default=1, help="rrolo: train on the windows ending at every k-th frame (a budget)"
    )
    p.add_argument(
        "--features-cache",
        type=Path,
        default=Path("runs/train/rrolo-features"),
        help="rrolo: where ReducedYOLO's features of the training frames are kept for the next run",
    )
    p.add_argument(
        "--out",
        required=True,
        type=Path,
        help="weights file to write (the best epoch), e.g. robots/weights/reduced_yolo.pt",
    )
    p.add_argument(
        "--water",
        type=float,
        default=0.0,
        help="YOLO/VGG: probability of the extra-water augmentation per image (0 = the paper's darknet augmentation)",
    )
    p.add_argument(
        "--checkpoint", type=Path, default=None, help="resumable state (default runs/train/<out stem>/last.ckpt)"
    )
    p.add_argument("--resume", action="store_true", help="continue from --checkpoint")


def run(args: argparse.Namespace) -> int:
    if args.model == "rrolo":
        return _rrolo(args)
    if args.model == "mdpm":
        return _mdpm(args)
    vgg = spec(args.model).head == "vgg"
    with usage_errors(ValueError):
        samples = [s for d in args.data for s in read_dataset(d)]
        val = read_dataset(args.val) if args.val else None
        if args.limit and len(samples) > args.limit:
            idx = np.random.default_rng([args.seed, 3]).choice(len(samples), args.limit, replace=False)
            samples = [samples[i] for i in sorted(idx)]
        ts = TrainSettings(
            model=args.model,
            epochs=args.epochs,
            batch=args.batch or (8 if vgg else 16),
            lr=args.lr or (1e-4 if vgg else 1e-3),
            seed=args.seed,
            val_fraction=args.val_fraction,
            threads=args.threads,
            imagenet=str(args.imagenet) if args.imagenet else "",
            init_from=str(args.init) if args.init else "",
            hard_from=str(args.hard_from) if args.hard_from else "",
            hard_weight=args.hard_weight,
            augment=AugmentSettings(water=args.water),
        )
        ck = args.checkpoint or Path("runs") / "train" / args.out.stem / "last.ckpt"
        summary = train(
            ts,
            samples,
            args.out,
            ck,
            val_samples=val,
            resume=args.resume,
            data_desc=" ".join(str(d) for d in args.data) + (f" (limit {args.limit})" if args.limit else ""),
        )
    print(json.dumps({k: v for k, v in summary.items() if k != "history"}))
    return 0


def _rrolo(args: argparse.Namespace) -> int:
    with usage_errors(ValueError):
        samples = [s for d in args.data for s in read_dataset(d)]
        rs = RROLOSettings(
            steps=args.steps,
            layers=args.layers,
            epochs=args.epochs,
            batch=args.batch or 16,
            lr=args.lr or 1e-4,
            seed=args.seed,
            val_fraction=args.val_fraction if args.val_fraction != 0.1 else 0.15,
            threads=args.threads,
            stride=args.stride,
            residual=args.residual,
        )
        summary = train_rrolo(rs, samples, args.features_from, args.out, cache=args.features_cache)
    print(json.dumps({k: v for k, v in summary.items() if k != "history"}))
    return 0


def _mdpm(args: argparse.Namespace) -> int:
    with usage_errors(ValueError):
        if args.limit < 0 or args.sequences < 1:
            raise ValueError(f"mdpm: --limit must be ≥ 0 and --sequences ≥ 1, got {args.limit} and {args.sequences}")
        samples = [s for d in args.data for s in read_dataset(d)]
        summary = fit_mdpm(
            samples,
            args.out,
            colour_frames=args.limit or 1500,
            amplitude_sequences=args.sequences,
            seed=args.seed,
            data_desc=" ".join(str(d) for d in args.data),
        )
    print(json.dumps({k: v for k, v in summary.items() if k != "history"}))
    return 0
