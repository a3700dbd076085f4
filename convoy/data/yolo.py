"""The YOLO directory layout: ``images/<stem>.jpg`` with ``labels/<stem>.txt``, one ``class cx cy w h`` per line.

Coordinates are normalised to the image; an empty label file means no robot is visible. A missing
label file is an error (an unlabelled image would silently count as a negative). Class 0 is a robot;
class 1 (:data:`DONT_CARE`) marks a robot only partly in the image, under the generator's visible
cut-off: the metrics neither reward nor penalise a detection on it, and training reads it as no robot.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path

from convoy.data.sample import DatasetError, Sample
from convoy.types import Box

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
ROBOT = 0
DONT_CARE = 1


def parse_label_line(line: str, where: str, classes: Iterable[int] = (ROBOT,)) -> Box | None:
    """One label line → a box (None for a blank line); ``DatasetError`` naming ``where`` when malformed."""
    parsed = _parse(line, where, classes)
    return None if parsed is None else parsed[1]


def _parse(line: str, where: str, classes: Iterable[int]) -> tuple[int, Box] | None:
    text = line.strip()
    if not text:
        return None
    parts = text.split()
    if len(parts) != 5:
        raise DatasetError(f"{where}: expected 'class cx cy w h', got {text!r}")
    try:
        cls = int(parts[0])
        cx, cy, w, h = (float(p) for p in parts[1:])
    except ValueError:
        raise DatasetError(f"{where}: expected an integer class and four numbers, got {text!r}") from None
    if cls not in set(classes):
        raise DatasetError(f"{where}: class {cls} is not one of {sorted(set(classes))}")
    vals = (cx, cy, w, h)
    if not all(math.isfinite(v) for v in vals) or not all(-1e-6 <= v <= 1 + 1e-6 for v in vals) or w <= 0 or h <= 0:
        raise DatasetError(f"{where}: cx cy w h must be normalised to [0, 1] with w, h > 0, got {text!r}")
    return cls, Box(cx, cy, w, h)


def read_label_file(path: Path) -> tuple[Box, ...]:
    """The robot boxes (class 0) of one label file."""
    return read_labels(path)[0]


def read_labels(path: Path) -> tuple[tuple[Box, ...], tuple[Box, ...]]:
    """The robot boxes (class 0) and the don't-care boxes (class 1) of one label file."""
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read label file ({exc.strerror})") from None
    parsed = [_parse(line, f"{path}:{i + 1}", (ROBOT, DONT_CARE)) for i, line in enumerate(lines)]
    rows = [p for p in parsed if p is not None]
    return tuple(b for c, b in rows if c == ROBOT), tuple(b for c, b in rows if c == DONT_CARE)


def format_label(boxes: Iterable[Box], cls: int = ROBOT) -> str:
    return "".join(f"{cls} {b.cx:.6f} {b.cy:.6f} {b.w:.6f} {b.h:.6f}\n" for b in boxes)


def is_yolo_dir(root: Path) -> bool:
    return (Path(root) / "images").is_dir() and (Path(root) / "labels").is_dir()


def read_yolo_dir(root: Path) -> list[Sample]:
    """Every image of a YOLO directory with its boxes, sorted by file name.

    When the directory's ``manifest.json`` says ``"sequences": true`` (the generator's first-person
    sets), stems are ``<sequence>_<frame number>`` and samples carry both; otherwise every image is
    its own sample (``sequence = ""``, ``frame`` = its index).
    """
    root = Path(root)
    if not is_yolo_dir(root):
        raise DatasetError(f"{root}: not a YOLO dataset directory (needs images/ and labels/)")
    images = sorted(p for p in (root / "images").iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise DatasetError(f"{root / 'images'}: no images ({', '.join(IMAGE_SUFFIXES)})")
    sequences = False
    manifest = root / "manifest.json"
    if manifest.is_file():
        try:
            sequences = bool(json.loads(manifest.read_text()).get("sequences", False))
        except (json.JSONDecodeError, AttributeError):
            raise DatasetError(f"{manifest}: not a JSON object") from None
    out = []
    for idx, img in enumerate(images):
        label = root / "labels" / f"{img.stem}.txt"
        if not label.is_file():
            raise DatasetError(f"{label}: label file missing for {img.name} (write an empty file for no robot)")
        seq, _, num = img.stem.rpartition("_")
        boxes, dont_care = read_labels(label)
        if sequences and seq and num.isdigit():
            out.append(Sample(img, boxes, seq, int(num), dont_care))
        else:
            out.append(Sample(img, boxes, "", idx, dont_care))
    return out
