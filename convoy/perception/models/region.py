"""YOLOv2 region head: anchors, decoding raw grid outputs to boxes, non-maximum suppression.

numpy only (no torch), so the ONNX Runtime detector needs nothing heavier. Layout (darknet's
region layer, ``notes/paper-code.md`` §1): the raw output of one image is (30, S, S), channel
``a·6 + k`` for anchor ``a`` and ``k`` in (tx, ty, tw, th, to, class logit). In cell (i, j) (column,
row) a box is ``cx = (i + σ(tx))/S``, ``cy = (j + σ(ty))/S``, ``w = aw·e^tw``, ``h = ah·e^th`` with the
anchor size ``(aw, ah)`` in normalised image units, and its confidence is ``σ(to)`` (a one-class
softmax is always 1).
"""

from __future__ import annotations

import numpy as np

ANCHORS_13: tuple[tuple[float, float], ...] = (
    (0.738768, 0.874946),
    (2.42204, 2.65704),
    (4.30971, 7.04493),
    (10.246, 4.59428),
    (12.6868, 11.8741),
)
"""The authors' region anchors (``yolo_1c.cfg``, ``tiny-yolo.cfg``), in cells of a 13×13 grid."""

ANCHORS: np.ndarray = np.asarray(ANCHORS_13, dtype=np.float32) / 13.0
"""The same anchors as fractions of the image (w, h): one set for every grid size.

For the 6×6 grid of ReducedYOLO (whose cfg is not public) the anchors keep their size in the
image rather than in cells, so both models predict the same box shapes [inference].
"""

NUM_ANCHORS = 5
CHANNELS_PER_ANCHOR = 6


def sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def decode(raw: np.ndarray, anchors: np.ndarray = ANCHORS) -> tuple[np.ndarray, np.ndarray]:
    """Decode one image's raw region output (30, S, S) to boxes (A·S·S, 4) ``cx, cy, w, h`` and scores (A·S·S,).

    Boxes are normalised to the network input (which is the whole image, resized without letterbox).
    """
    raw = np.asarray(raw, dtype=np.float32)
    if raw.ndim != 3 or raw.shape[0] != NUM_ANCHORS * CHANNELS_PER_ANCHOR or raw.shape[1] != raw.shape[2]:
        raise ValueError(f"region output must be (30, S, S), got {raw.shape}")
    s = raw.shape[1]
    t = raw.reshape(NUM_ANCHORS, CHANNELS_PER_ANCHOR, s, s)
    cols = np.arange(s, dtype=np.float32)[None, None, :]
    rows = np.arange(s, dtype=np.float32)[None, :, None]
    with np.errstate(over="ignore"):
        cx = (cols + sigmoid(t[:, 0])) / s
        cy = (rows + sigmoid(t[:, 1])) / s
        w = anchors[:, 0, None, None] * np.exp(np.minimum(t[:, 2], 10.0))
        h = anchors[:, 1, None, None] * np.exp(np.minimum(t[:, 3], 10.0))
        score = sigmoid(t[:, 4])
    boxes = np.stack([cx, cy, w, h], axis=-1).reshape(-1, 4)
    return boxes, score.reshape(-1)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box in ``a`` (N, 4) with every box in ``b`` (M, 4), both ``cx, cy, w, h``."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    ax0, ay0 = a[:, 0] - a[:, 2] / 2, a[:, 1] - a[:, 3] / 2
    ax1, ay1 = a[:, 0] + a[:, 2] / 2, a[:, 1] + a[:, 3] / 2
    bx0, by0 = b[:, 0] - b[:, 2] / 2, b[:, 1] - b[:, 3] / 2
    bx1, by1 = b[:, 0] + b[:, 2] / 2, b[:, 1] + b[:, 3] / 2
    iw = np.clip(np.minimum(ax1[:, None], bx1[None]) - np.maximum(ax0[:, None], bx0[None]), 0, None)
    ih = np.clip(np.minimum(ay1[:, None], by1[None]) - np.maximum(ay0[:, None], by0[None]), 0, None)
    inter = iw * ih
    union = (a[:, 2] * a[:, 3])[:, None] + (b[:, 2] * b[:, 3])[None] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou: float, limit: int) -> np.ndarray:
    """Indices of the boxes kept by greedy non-maximum suppression, highest score first (at most ``limit``)."""
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    while order.size and len(keep) < limit:
        i = int(order[0])
        keep.append(i)
        if order.size == 1:
            break
        overlap = iou_matrix(boxes[i : i + 1], boxes[order[1:]])[0]
        order = order[1:][overlap <= iou]
    return np.asarray(keep, dtype=np.int64)
