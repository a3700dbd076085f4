"""COCO-style JSON annotations (``images``, ``annotations`` with pixel ``bbox = [x, y, w, h]``, ``categories``)."""

from __future__ import annotations

import json
from pathlib import Path

from convoy.data.sample import DatasetError, Sample
from convoy.types import Box


def read_coco(path: Path, images_dir: Path | None = None, category: str | int | None = None) -> list[Sample]:
    """Samples from a COCO JSON file; images are resolved against ``images_dir`` (default: the JSON's folder).

    ``category`` (a name or id) keeps only that category's boxes; by default every annotation counts
    as the robot. Images without annotations are negatives. ``DatasetError`` names the file and the
    entry that is malformed.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: not a readable JSON file ({exc})") from None
    if (
        not isinstance(doc, dict)
        or not isinstance(doc.get("images"), list)
        or not isinstance(doc.get("annotations", []), list)
    ):
        raise DatasetError(f"{path}: expected a COCO object with 'images' and 'annotations' lists")
    base = Path(images_dir) if images_dir is not None else path.parent
    cat_id: int | None = None
    if category is not None:
        cats = doc.get("categories", [])
        if isinstance(category, int):
            cat_id = category
        else:
            found = [c.get("id") for c in cats if isinstance(c, dict) and c.get("name") == category]
            if not found:
                names = [c.get("name") for c in cats if isinstance(c, dict)]
                raise DatasetError(f"{path}: no category {category!r}; categories: {names}")
            cat_id = int(found[0])
    images: dict[int, dict] = {}
    for i, im in enumerate(doc["images"]):
        try:
            images[int(im["id"])] = {"file": str(im["file_name"]), "w": float(im["width"]), "h": float(im["height"])}
        except (KeyError, TypeError, ValueError):
            raise DatasetError(f"{path}: images[{i}] needs id, file_name, width and height") from None
        if images[int(im["id"])]["w"] <= 0 or images[int(im["id"])]["h"] <= 0:
            raise DatasetError(f"{path}: images[{i}] has a non-positive size")
    boxes: dict[int, list[Box]] = {k: [] for k in images}
    for i, ann in enumerate(doc.get("annotations", [])):
        try:
            image_id = int(ann["image_id"])
            x, y, w, h = (float(v) for v in ann["bbox"])
        except (KeyError, TypeError, ValueError):
            raise DatasetError(f"{path}: annotations[{i}] needs image_id and bbox [x, y, w, h]") from None
        if image_id not in images:
            raise DatasetError(f"{path}: annotations[{i}] refers to unknown image_id {image_id}")
        if cat_id is not None and ann.get("category_id") != cat_id:
            continue
        if w <= 0 or h <= 0:
            continue
        iw, ih = images[image_id]["w"], images[image_id]["h"]
        boxes[image_id].append(Box.from_xyxy(x / iw, y / ih, (x + w) / iw, (y + h) / ih).clipped())
    return [Sample(base / images[k]["file"], tuple(boxes[k]), "", n) for n, k in enumerate(sorted(images))]
