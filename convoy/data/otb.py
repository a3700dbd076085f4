"""The paper's dataset layout (AquaBoxDataset, OTB-style): ``<root>/<sequence>/img/NNNN.jpg`` + ``groundtruth_rect.txt``.

One line of ``groundtruth_rect.txt`` per frame (1-based, ``%04d`` file names), four numbers
separated by commas, tabs or spaces. Two conventions exist (``notes/paper-code.md`` §3): integer
pixels ``x1, y1, w, h`` (top-left; what the authors' loader parses) or normalised
``cx, cy, w, h`` (what their README says). A file whose numbers are all within [0, 1] and not all
integers is read as normalised, otherwise as pixels. An all-zero line means the robot is absent.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from convoy.data.sample import DatasetError, Sample
from convoy.data.yolo import IMAGE_SUFFIXES
from convoy.types import Box

_SPLIT = re.compile(r"[,\t ]+")


def is_otb_root(root: Path) -> bool:
    root = Path(root)
    return (root / "groundtruth_rect.txt").is_file() or any(
        (d / "groundtruth_rect.txt").is_file() for d in root.iterdir() if d.is_dir()
    )


def _parse(path: Path) -> list[tuple[float, float, float, float]]:
    rows = []
    for i, line in enumerate(path.read_text().splitlines()):
        text = line.strip()
        if not text:
            continue
        parts = [p for p in _SPLIT.split(text) if p]
        if len(parts) != 4:
            raise DatasetError(f"{path}:{i + 1}: expected four numbers x, y, w, h, got {text!r}")
        try:
            vals = tuple(float(p) for p in parts)
        except ValueError:
            raise DatasetError(f"{path}:{i + 1}: expected four numbers, got {text!r}") from None
        if not all(math.isfinite(v) for v in vals) or vals[2] < 0 or vals[3] < 0:
            raise DatasetError(f"{path}:{i + 1}: expected finite numbers with w, h ≥ 0, got {text!r}")
        rows.append(vals)  # type: ignore[arg-type]
    return rows


def read_sequence(seq_dir: Path) -> list[Sample]:
    """The frames of one sequence with their boxes (converted to normalised centre boxes)."""
    import cv2

    seq_dir = Path(seq_dir)
    gt = seq_dir / "groundtruth_rect.txt"
    if not gt.is_file():
        raise DatasetError(f"{gt}: missing")
    rows = _parse(gt)
    img_dir = seq_dir / "img"
    frames = sorted(p for p in img_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES) if img_dir.is_dir() else []
    if not frames:
        raise DatasetError(f"{img_dir}: no frames")
    if len(rows) < len(frames):
        raise DatasetError(f"{gt}: {len(rows)} lines for {len(frames)} frames in {img_dir}")
    first = cv2.imread(str(frames[0]))
    if first is None:
        raise DatasetError(f"{frames[0]}: not a readable image")
    ih, iw = first.shape[:2]
    flat = [v for r in rows for v in r]
    normalised = all(0.0 <= v <= 1.0 for v in flat) and not all(float(v).is_integer() for v in flat)
    out = []
    for k, (frame, (a, b, c, d)) in enumerate(zip(frames, rows[: len(frames)], strict=True)):
        if a == b == c == d == 0 or c == 0 or d == 0:
            boxes: tuple[Box, ...] = ()
        elif normalised:
            boxes = (Box(a, b, c, d).clipped(),)
        else:
            boxes = (Box.from_xyxy(a / iw, b / ih, (a + c) / iw, (b + d) / ih).clipped(),)
        num = int(frame.stem) if frame.stem.isdigit() else k + 1
        out.append(Sample(frame, boxes, seq_dir.name, num))
    return out


def read_otb(root: Path) -> list[Sample]:
    """Every sequence under ``root`` (or ``root`` itself when it is one sequence), sequences sorted by name."""
    root = Path(root)
    if (root / "groundtruth_rect.txt").is_file():
        return read_sequence(root)
    seqs = sorted(d for d in root.iterdir() if d.is_dir() and (d / "groundtruth_rect.txt").is_file())
    if not seqs:
        raise DatasetError(f"{root}: no <sequence>/groundtruth_rect.txt found")
    return [s for d in seqs for s in read_sequence(d)]
