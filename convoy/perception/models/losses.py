"""The YOLOv2 region loss (darknet's ``region_layer.c``) for one class, in PyTorch.

Per image and ground-truth box: the cell holding the box centre and the anchor whose shape best
matches it (``bias_match``) are responsible for it. Their coordinates regress to the box
(``σ(tx), σ(ty)`` to the offset in the cell, ``tw, th`` to ``log(w / anchor_w)``), weighted
``coord_scale · (2 − w·h)``; their objectness ``σ(to)`` regresses to the IoU of the predicted box with
the truth (``rescore``), weighted ``object_scale``. Every other prediction whose best IoU with any
truth is below ``thresh`` has its objectness pushed to 0 with weight ``noobject_scale``. During the
first ``prior_samples`` images every prediction is also pulled weakly (0.01) to its anchor, which
steadies the start. The class term vanishes for one class and is left out. Sums of squares,
divided by the batch size. Defaults are the authors' ``[region]`` values (``notes/paper-code.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from convoy.perception.models.region import ANCHORS, CHANNELS_PER_ANCHOR, NUM_ANCHORS


@dataclass(frozen=True)
class RegionLossSettings:
    object_scale: float = 5.0
    noobject_scale: float = 1.0
    coord_scale: float = 1.0
    thresh: float = 0.6
    prior_scale: float = 0.01
    prior_samples: int = 12800


def _corners(t: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """``x0, y0, x1, y1`` of boxes ``..., 4`` given as cx, cy, w, h."""
    return t[..., 0] - t[..., 2] / 2, t[..., 1] - t[..., 3] / 2, t[..., 0] + t[..., 2] / 2, t[..., 1] + t[..., 3] / 2


def _iou_cxcywh(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """IoU of boxes broadcast against each other (``..., 4`` as cx, cy, w, h)."""
    ax0, ay0, ax1, ay1 = _corners(a)
    bx0, by0, bx1, by1 = _corners(b)
    iw = (torch.minimum(ax1, bx1) - torch.maximum(ax0, bx0)).clamp(min=0)
    ih = (torch.minimum(ay1, by1) - torch.maximum(ay0, by0)).clamp(min=0)
    inter = iw * ih
    union = a[..., 2] * a[..., 3] + b[..., 2] * b[..., 3] - inter
    return inter / union.clamp(min=1e-12)


class RegionLoss(torch.nn.Module):
    """``loss(raw, boxes, counts, seen)``: raw (N, 30, S, S); boxes (N, K, 4) normalised cx, cy, w, h,
    the first ``counts[n]`` rows of image n valid; ``seen`` images trained on before this batch.

    Returns the scalar loss and a dict of its parts (floats) for logging.
    """

    def __init__(self, settings: RegionLossSettings | None = None, anchors: np.ndarray = ANCHORS) -> None:
        super().__init__()
        self.s = settings or RegionLossSettings()
        self.register_buffer("anchors", torch.as_tensor(np.asarray(anchors, dtype=np.float32)))

    def forward(
        self, raw: torch.Tensor, boxes: torch.Tensor, counts: torch.Tensor, seen: int = 1 << 30
    ) -> tuple[torch.Tensor, dict[str, float]]:
        n, c, s, s2 = raw.shape
        if c != NUM_ANCHORS * CHANNELS_PER_ANCHOR or s != s2:
            raise ValueError(f"region output must be (N, 30, S, S), got {tuple(raw.shape)}")
        t = raw.view(n, NUM_ANCHORS, CHANNELS_PER_ANCHOR, s, s)
        sx, sy = torch.sigmoid(t[:, :, 0]), torch.sigmoid(t[:, :, 1])
        tw, th = t[:, :, 2], t[:, :, 3]
        obj = torch.sigmoid(t[:, :, 4])
        cols = torch.arange(s, dtype=raw.dtype, device=raw.device).view(1, 1, 1, s)
        rows = torch.arange(s, dtype=raw.dtype, device=raw.device).view(1, 1, s, 1)
        aw = self.anchors[:, 0].view(1, -1, 1, 1)
        ah = self.anchors[:, 1].view(1, -1, 1, 1)
        pred = torch.stack(
            [(cols + sx) / s, (rows + sy) / s, aw * torch.exp(tw.clamp(max=10)), ah * torch.exp(th.clamp(max=10))],
            dim=-1,
        )  # (N, A, S, S, 4)

        k = boxes.shape[1]
        valid = torch.arange(k, device=raw.device).view(1, k) < counts.view(n, 1)  # (N, K)
        with torch.no_grad():
            if k:
                ious = _iou_cxcywh(pred.detach().unsqueeze(-2), boxes.view(n, 1, 1, 1, k, 4))  # (N, A, S, S, K)
                ious = ious.masked_fill(~valid.view(n, 1, 1, 1, k), 0.0)
                best = ious.max(dim=-1).values
            else:
                best = torch.zeros_like(obj)
            noobj_mask = (best < self.s.thresh).to(raw.dtype)

        zero = raw.sum() * 0.0
        coord = zero.clone()
        objective = zero.clone()
        resp_mask = torch.zeros_like(obj)
        anchors = self.anchors.cpu().numpy()
        for b in range(n):
            for g in range(int(counts[b])):
                gx, gy, gw, gh = (float(v) for v in boxes[b, g])
                if gw <= 0 or gh <= 0:
                    continue
                i = min(max(int(gx * s), 0), s - 1)
                j = min(max(int(gy * s), 0), s - 1)
                inter = np.minimum(anchors[:, 0], gw) * np.minimum(anchors[:, 1], gh)
                shape_iou = inter / (anchors[:, 0] * anchors[:, 1] + gw * gh - inter)
                a = int(np.argmax(shape_iou))
                scale = self.s.coord_scale * (2.0 - gw * gh)
                tx_t, ty_t = gx * s - i, gy * s - j
                tw_t = float(np.log(gw / float(self.anchors[a, 0])))
                th_t = float(np.log(gh / float(self.anchors[a, 1])))
                coord = coord + scale * (
                    (sx[b, a, j, i] - tx_t) ** 2
                    + (sy[b, a, j, i] - ty_t) ** 2
                    + (tw[b, a, j, i] - tw_t) ** 2
                    + (th[b, a, j, i] - th_t) ** 2
                )
                gt = boxes[b, g].view(1, 4)
                iou = _iou_cxcywh(pred[b, a, j, i].detach().view(1, 4), gt)[0]
                objective = objective + self.s.object_scale * (obj[b, a, j, i] - iou) ** 2
                resp_mask[b, a, j, i] = 1.0
        noobj = self.s.noobject_scale * ((obj**2) * noobj_mask * (1.0 - resp_mask)).sum()
        prior = zero.clone()
        if seen < self.s.prior_samples:
            prior = self.s.prior_scale * ((sx - 0.5) ** 2 + (sy - 0.5) ** 2 + tw**2 + th**2).mul(1.0 - resp_mask).sum()
        total = (coord + objective + noobj + prior) / n
        parts = {
            k: float(v.detach()) / n
            for k, v in (("coord", coord), ("obj", objective), ("noobj", noobj), ("prior", prior))
        }
        return total, parts
