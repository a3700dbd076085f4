"""Open a labelled dataset of any supported format: YOLO directory, COCO JSON, the paper's layout, MOTChallenge, masks."""

from __future__ import annotations

import argparse
from pathlib import Path

from convoy.data import coco, masks, mot, otb, yolo
from convoy.data.sample import DatasetError, Sample

FORMATS = ("auto", "yolo", "coco", "otb", "mot", "masks")


def detect_format(path: Path) -> str:
    """The format of ``path``: ``coco`` (a .json file), ``yolo``, ``mot``, ``otb``; ``DatasetError`` if none fits."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file or directory")
    if path.is_file() and path.suffix == ".json":
        return "coco"
    if path.is_dir():
        if yolo.is_yolo_dir(path):
            return "yolo"
        if (path / "seqinfo.ini").is_file() or any((d / "seqinfo.ini").is_file() for d in path.iterdir() if d.is_dir()):
            return "mot"
        if otb.is_otb_root(path):
            return "otb"
        if masks.is_mask_dir(path):
            return "masks"
    raise DatasetError(
        f"{path}: not a dataset I can read (formats: YOLO images/+labels/, COCO .json, "
        "<seq>/img + groundtruth_rect.txt, MOTChallenge <seq>/seqinfo.ini, <image> + <image>robot_mask.bmp)"
    )


def read_dataset(path: Path, fmt: str = "auto") -> list[Sample]:
    """All samples of the dataset at ``path`` in the given (or detected) format."""
    path = Path(path)
    if fmt not in FORMATS:
        raise DatasetError(f"unknown dataset format {fmt!r}; known: {', '.join(FORMATS)}")
    if fmt == "auto":
        fmt = detect_format(path)
    if fmt == "yolo":
        return yolo.read_yolo_dir(path)
    if fmt == "coco":
        return coco.read_coco(path)
    if fmt == "otb":
        return otb.read_otb(path)
    if fmt == "masks":
        return masks.read_masks(path)
    if (path / "seqinfo.ini").is_file():
        return mot.read_sequence(path)
    seqs = sorted(d for d in path.iterdir() if d.is_dir() and (d / "seqinfo.ini").is_file())
    return [s for d in seqs for s in mot.read_sequence(d)]


def add_data_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--data PATH`` (required, repeatable): a dataset in any format :func:`read_dataset` reads."""
    formats = "YOLO dir, COCO .json, <seq>/img+groundtruth_rect.txt, MOTChallenge"
    parser.add_argument("--data", required=True, type=Path, action="append", help=f"{what} ({formats}); repeatable")
