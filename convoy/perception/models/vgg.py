"""The paper's VGG16 variants (§IV-A-1): 16a, 16b, 16c, 15 and 8, with the L1 + cross-entropy loss.

Each is the first ``convs`` convolutional layers of VGG16 (ReLU, the 2×2 max-pools of the blocks they
belong to, and a closing pool when the cut falls inside a block [inference]), then two fully connected
layers of ``width`` units (ReLU, or PReLU for 16b, optionally batch-normalised) and a 5-unit sigmoid
output ``(x, y, w, h, p)``: top-left corner, size, all normalised to [0, 1], and the probability that
the robot is in the image. Input 224×224 RGB, ImageNet-normalised inside the network.

=======  =====  =====  =====  ==========  ===========================
variant  convs  width  act    batch norm  trainable convs (pretrained)
=======  =====  =====  =====  ==========  ===========================
vgg16a   13     128    ReLU   yes         none
vgg16b   13     128    PReLU  no          the top one; L2 on the FCs
vgg16c   13     228    ReLU   no          the top two
vgg15    12     128    ReLU   yes         none; L2 on the FCs
vgg8     8      128    ReLU   yes         none
=======  =====  =====  =====  ==========  ===========================

With ImageNet weights (:func:`load_imagenet`, a torchvision ``vgg16`` state dict from a local file)
the convs are frozen as the table says. Without them there is nothing to freeze: every layer trains
from scratch (what the shipped model cards state).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional as F

VGG16_CONVS = (64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M")
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class VGGVariant:
    name: str
    convs: int
    width: int
    prelu: bool
    batch_norm: bool
    trainable_top_convs: int
    l2: float  # weight of the Euclidean penalty on the FC weights (0 = none)


VARIANTS: dict[str, VGGVariant] = {
    v.name: v
    for v in (
        VGGVariant("vgg16a", 13, 128, False, True, 0, 0.0),
        VGGVariant("vgg16b", 13, 128, True, False, 1, 5e-4),
        VGGVariant("vgg16c", 13, 228, False, False, 2, 0.0),
        VGGVariant("vgg15", 12, 128, False, True, 0, 5e-4),
        VGGVariant("vgg8", 8, 128, False, True, 0, 0.0),
    )
}


def _features(convs: int) -> tuple[nn.Sequential, int, int]:
    """torchvision's ``vgg16().features`` cut after ``convs`` convs; indices match its state dict keys.

    Returns the module, its output channels and the number of 2×2 pools (so the output side is 224 / 2^pools).
    """
    layers: list[nn.Module] = []
    c, seen, pools = 3, 0, 0
    for item in VGG16_CONVS:
        if item == "M":
            layers.append(nn.MaxPool2d(2, 2))
            pools += 1
            if seen == convs:
                break
            continue
        if seen == convs:  # the cut falls inside a block: close it with its pool
            layers.append(nn.MaxPool2d(2, 2))
            pools += 1
            break
        layers += [nn.Conv2d(c, int(item), 3, padding=1), nn.ReLU(inplace=True)]
        c = int(item)
        seen += 1
    return nn.Sequential(*layers), c, pools


class VGGDetectorNet(nn.Module):
    """A VGG variant; ``forward`` maps (N, 3, 224, 224) RGB in [0, 1] to (N, 5) sigmoid outputs."""

    def __init__(self, variant: VGGVariant, input_size: int = 224) -> None:
        super().__init__()
        self.variant = variant
        self.features, channels, pools = _features(variant.convs)
        side = input_size // 2**pools
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

        def act(width: int) -> nn.Module:
            return nn.PReLU(width) if variant.prelu else nn.ReLU(inplace=True)

        fc: list[nn.Module] = [nn.Flatten()]
        c_in = channels * side * side
        for _ in range(2):
            fc.append(nn.Linear(c_in, variant.width))
            if variant.batch_norm:
                fc.append(nn.BatchNorm1d(variant.width))
            fc.append(act(variant.width))
            c_in = variant.width
        fc.append(nn.Linear(c_in, 5))
        self.head = nn.Sequential(*fc)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.head(self.features((x - self.mean) / self.std)))

    def conv_layers(self) -> list[nn.Conv2d]:
        return [m for m in self.features if isinstance(m, nn.Conv2d)]

    def freeze_pretrained(self) -> None:
        """Freeze the convs the paper keeps fixed (all but the top ``trainable_top_convs``)."""
        convs = self.conv_layers()
        keep = len(convs) - self.variant.trainable_top_convs
        for conv in convs[:keep]:
            for p in conv.parameters():
                p.requires_grad_(False)

    def regularisation(self) -> torch.Tensor:
        """The Euclidean penalty on the FC weights (zero for variants without it)."""
        if not self.variant.l2:
            return torch.zeros(())
        return self.variant.l2 * sum((m.weight**2).sum() for m in self.head if isinstance(m, nn.Linear))


def build(name: str) -> VGGDetectorNet:
    return VGGDetectorNet(VARIANTS[name])


def load_imagenet(model: VGGDetectorNet, path: Path) -> int:
    """Copy the conv weights of a torchvision ``vgg16`` state dict at ``path`` into ``model`` and freeze them.

    Returns the number of tensors copied. Raises ``ValueError`` naming the file when it is not such
    a state dict or its shapes do not match.
    """
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a bad file
        raise ValueError(f"{path}: not a readable torch state dict ({type(exc).__name__}: {exc})") from None
    if isinstance(state, dict) and "state_dict" in state:
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise ValueError(f"{path}: expected a torchvision vgg16 state dict, got {type(state).__name__}")
    own = model.features.state_dict()
    copied = {}
    for key, tensor in own.items():
        src = state.get(f"features.{key}")
        if src is None:
            raise ValueError(f"{path}: missing features.{key}; expected a torchvision vgg16 state dict")
        if tuple(src.shape) != tuple(tensor.shape):
            raise ValueError(f"{path}: features.{key} has shape {tuple(src.shape)}, expected {tuple(tensor.shape)}")
        copied[key] = src
    model.features.load_state_dict(copied)
    model.freeze_pretrained()
    return len(copied)


def vgg_loss(pred: torch.Tensor, target: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
    """The paper's loss, averaged over the batch: L1 on (x, y, w, h) for images with the robot, plus BCE on p.

    ``pred`` (N, 5) sigmoid outputs, ``target`` (N, 4) top-left boxes, ``present`` (N,) in {0, 1}.
    """
    l1 = (pred[:, :4] - target).abs().sum(dim=1) * present
    bce = F.binary_cross_entropy(pred[:, 4].clamp(1e-7, 1 - 1e-7), present, reduction="none")
    return (l1 + bce).mean()
