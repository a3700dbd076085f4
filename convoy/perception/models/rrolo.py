"""RROLO, the recurrent ReducedYOLO of §IV-C: an LSTM over n frames of ReducedYOLO features and its best box.

Input per frame (1086 values, ``notes/paper-code.md`` §5 and §9): the flattened 6×6×30 raw region
tensor of ReducedYOLO (1080, row-major over (row, column, channel) as darkflow lays it out), then
the six values of its most confident detection ``[0, cx, cy, w, h, confidence]`` (zeros when it
finds nothing; the paper feeds the *most confident* box, never the one closest to the truth).

Network: ``z`` stacked LSTM layers of 1086 units (hidden size = input size, as in ROLO; PyTorch's
LSTM has no peepholes, the authors' TF cell had them), the output of the **last** step through
fully connected layers 1086 → 1086 → 256 → 32 → 5, all sigmoid, with dropout (keep 0.6) on the
dense layers while training. Output ``(cx, cy, w, h, p)`` in [0, 1].

The residual variant (``residual=True``, rows ``rrolo-res-nN-zZ``; not the paper's network): the same
LSTM and layers, with the last sigmoid dropped, give a correction in logit space to ReducedYOLO's most
recent detection in the window, box and confidence, so ``sigmoid(logit(prior) + head)``. The last layer
starts at zero, so an untrained model outputs ReducedYOLO's own detection; where the window holds none,
the prior is the empty box at confidence 0 (kept ``PRIOR_EPS`` inside (0, 1)).

Loss (the paper's equation, one sample; summed over the batch and halved like ``tf.nn.l2_loss``)::

    I·α_coord·[(√x̄ − √x)² + (√ȳ − √y)² + (√w̄ − √w)² + (√h̄ − √h)²]
    + I·α_obj·(IoU − p)² + (1 − I)·α_noobj·(IoU − p)²,   α = 5, 1, 0.5

with I = 1 when the robot is in the last frame and IoU = 0 when it is not. (The released code
takes no square root of x and y; the paper's formula does; we follow the paper.)

Weights file (``format = "convoy-rrolo"``, ``version = 2``; version 1, before the input scaling, is refused): ``{"format", "version", "model": "rrolo",
"steps", "layers", "residual" (absent: False), "features_sha256": digest of the ReducedYOLO .pt it learnt from, "state_dict",
"meta"}``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from convoy.perception.models.weights import WeightsError, _write, read_weights
from convoy.types import Detection

FEATURES = 1080
BOX_VALUES = 6
INPUT = FEATURES + BOX_VALUES
COORD, OBJ, NOOBJ = 5.0, 1.0, 0.5
FORMAT = "convoy-rrolo"
VERSION = 2  # 2: inputs standardised (input_mean, input_std in the state dict)
PRIOR_EPS = 1e-3  # the residual variant's prior box is kept this far inside (0, 1) before its logit


def frame_features(raw: np.ndarray, detections: Sequence[Detection]) -> np.ndarray:
    """The 1086-vector of one frame: ReducedYOLO's raw (30, 6, 6) output and its most confident detection."""
    raw = np.asarray(raw, dtype=np.float32)
    if raw.shape != (30, 6, 6):
        raise ValueError(f"RROLO needs ReducedYOLO's (30, 6, 6) output, got {raw.shape}")
    best = max(detections, key=lambda d: d.confidence, default=None)
    box = np.zeros(BOX_VALUES, np.float32)
    if best is not None:
        box[1:] = (best.box.cx, best.box.cy, best.box.w, best.box.h, best.confidence)
    return np.concatenate([raw.transpose(1, 2, 0).reshape(-1), box])


def windows(features: np.ndarray, n: int) -> np.ndarray:
    """(T, 1086) features of one sequence → (T, n, 1086): for each frame, it and the n − 1 before it.

    Frames before the sequence start repeat its first frame, as the detector does before it has n.
    """
    t = features.shape[0]
    idx = np.arange(t)[:, None] + np.arange(-n + 1, 1)[None, :]
    return features[np.clip(idx, 0, t - 1)]


class RROLO(nn.Module):
    """``forward((B, n, 1086)) -> (B, 5)`` sigmoid ``(cx, cy, w, h, p)``."""

    def __init__(self, layers: int = 1, hidden: int = INPUT, keep_prob: float = 0.6, residual: bool = False) -> None:
        super().__init__()
        if layers < 1:
            raise ValueError(f"RROLO layers must be ≥ 1, got {layers}")
        self.layers, self.hidden, self.residual = layers, hidden, residual
        # each input value standardised by the training frames' mean and spread (set by the trainer,
        # saved in the state dict): the region logits (spread ≈ 3) would otherwise drown the best box (≈ 0.1)
        self.register_buffer("input_mean", torch.zeros(INPUT))
        self.register_buffer("input_std", torch.ones(INPUT))
        self.lstm = nn.LSTM(INPUT, hidden, num_layers=layers, batch_first=True)
        drop = 1.0 - keep_prob
        self.head = nn.Sequential(
            nn.Dropout(drop),
            nn.Linear(hidden, INPUT),
            nn.Sigmoid(),
            nn.Dropout(drop),
            nn.Linear(INPUT, 256),
            nn.Sigmoid(),
            nn.Dropout(drop),
            nn.Linear(256, 32),
            nn.Sigmoid(),
            nn.Linear(32, 5),
            *([] if residual else [nn.Sigmoid()]),
        )
        with torch.no_grad():
            for name, p in self.lstm.named_parameters():
                if "weight" in name:
                    p.uniform_(-0.05, 0.05)  # TF's uniform init, scaled down for 1086 inputs
            if residual:  # start as ReducedYOLO's own box and confidence: the correction begins at zero
                self.head[-1].weight.zero_()
                self.head[-1].bias.zero_()

    def set_input_scaling(self, features: np.ndarray) -> None:
        """Standardise inputs by the mean and spread of ``features`` (N, 1086), the training frames'."""
        f = torch.as_tensor(np.asarray(features, np.float32).reshape(-1, INPUT))
        self.input_mean.copy_(f.mean(0))
        self.input_std.copy_(f.std(0).clamp(min=1e-3))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out, _ = self.lstm((x - self.input_mean) / self.input_std)
        y = self.head(out[:, -1])
        if not self.residual:
            return y
        prior = latest_box(x).clamp(PRIOR_EPS, 1 - PRIOR_EPS)
        return torch.sigmoid(torch.logit(prior) + y)


def latest_box(x: torch.Tensor) -> torch.Tensor:
    """(B, n, 1086) windows → (B, 5): ReducedYOLO's most recent box and its confidence in each window
    (zeros where it found none)."""
    conf = x[:, :, FEATURES + 5]
    seen = conf > 0
    step = torch.arange(1, x.shape[1] + 1, device=x.device) * seen
    idx = step.argmax(dim=1)
    box = x[torch.arange(x.shape[0], device=x.device), idx, FEATURES + 1 :]
    return box * seen.any(dim=1, keepdim=True)


def _iou(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    p0, p1 = pred[:, :2] - pred[:, 2:4] / 2, pred[:, :2] + pred[:, 2:4] / 2
    g0, g1 = gt[:, :2] - gt[:, 2:4] / 2, gt[:, :2] + gt[:, 2:4] / 2
    wh = (torch.minimum(p1, g1) - torch.maximum(p0, g0)).clamp(min=0)
    inter = wh[:, 0] * wh[:, 1]
    union = pred[:, 2] * pred[:, 3] + gt[:, 2] * gt[:, 3] - inter
    return inter / union.clamp(min=1e-9)


def rrolo_loss(pred: torch.Tensor, gt: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
    """The paper's RROLO objective (see the module docstring); ``gt`` (B, 4) cx, cy, w, h, ``present`` (B,)."""
    coords = pred[:, :4].clamp(0, 1)
    coord = ((coords.sqrt() - gt.clamp(0, 1).sqrt()) ** 2).sum(dim=1)
    iou = (_iou(coords, gt) * present).detach()
    conf = (iou - pred[:, 4]) ** 2
    per = present * (COORD * coord + OBJ * conf) + (1 - present) * NOOBJ * conf
    return per.sum() / 2


def save_rrolo(path: Path, model: RROLO, steps: int, features_sha256: str, meta: dict[str, Any]) -> None:
    """Write ``model`` (trained on windows of ``steps`` frames of the ReducedYOLO with that digest) to ``path``."""
    _write(
        path,
        {
            "format": FORMAT,
            "version": VERSION,
            "model": "rrolo",
            "steps": steps,
            "layers": model.layers,
            "residual": model.residual,
            "features_sha256": features_sha256,
            "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
            "meta": meta,
        },
    )


def load_rrolo(path: Path) -> tuple[RROLO, dict[str, Any]]:
    """The RROLO module (eval mode) and the file's header (steps, layers, features_sha256, meta)."""
    blob = read_weights(path, FORMAT, VERSION)
    model = RROLO(layers=int(blob["layers"]), residual=bool(blob.get("residual", False)))
    try:
        model.load_state_dict(blob["state_dict"])
    except RuntimeError as exc:
        raise WeightsError(f"{path}: state dict does not fit RROLO z={blob['layers']}: {str(exc)[:160]}") from None
    return model.eval(), {k: v for k, v in blob.items() if k != "state_dict"}
