"""Weights files: one ``torch.save`` dict, checked on load so a bad file fails clearly.

Format of a detector network (``format = "convoy-detector"``, ``version = 1``)::

    {"format", "version", "model": registry name, "input_size": [w, h],
     "state_dict": {name: tensor}, "meta": {free-form: how it was trained, its threshold, scores}}

(RROLO's own format is in :mod:`.rrolo`.) Loading uses ``torch.load(weights_only=True)``, so a file
can hold no code. torch is imported inside the functions that read or write tensors: the ONNX
Runtime path needs :class:`WeightsError` and :func:`file_digest` from here without importing torch.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

from convoy.files import atomic_path
from convoy.perception.models import spec

if TYPE_CHECKING:
    import torch

FORMAT = "convoy-detector"
VERSION = 1


class WeightsError(ValueError):
    """A weights file is missing, unreadable, of another model, or does not fit the network; names the file."""


def file_digest(path: Path) -> str:
    """The sha256 of the file at ``path`` (hex), which ties an ONNX export or RROLO to its ``.pt``."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def save_weights(path: Path, model_name: str, model: torch.nn.Module, meta: dict[str, Any] | None = None) -> None:
    """Write ``model``'s state dict with its name and metadata to ``path`` (atomically, via a temp file)."""
    sp = spec(model_name)
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    blob = {
        "format": FORMAT,
        "version": VERSION,
        "model": model_name,
        "input_size": list(sp.input_size),
        "state_dict": state,
        "meta": dict(meta or {}),
    }
    _write(path, blob)


def _write(path: Path, blob: dict[str, Any]) -> None:
    """``torch.save`` via a temporary file, so a reader never sees half a file."""
    import torch

    with atomic_path(path) as tmp:
        torch.save(blob, tmp)


def store_threshold(path: Path, threshold: float, source: dict[str, Any]) -> None:
    """Write ``threshold`` as the confidence floor of the weights at ``path`` (``source``: where it was chosen).

    A robot whose ``detector.confidence`` is unset uses it. The one training chose is kept as
    ``meta["threshold_trained"]`` (however often this is called); the weights themselves are untouched.
    """
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"threshold must be in [0, 1], got {threshold!r}")
    blob = read_weights(path)
    meta = dict(blob.get("meta") or {})
    if "threshold" in meta:
        meta.setdefault("threshold_trained", meta["threshold"])
    meta["threshold"] = float(threshold)
    meta["threshold_source"] = dict(source)
    blob["meta"] = meta
    _write(Path(path), blob)


def read_weights(path: Path, fmt: str = FORMAT, version: int = VERSION) -> dict[str, Any]:
    """The checked contents of a weights file of format ``fmt``; ``WeightsError`` naming the file when it is not one."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"{path}: weights file not found")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file raises many different types inside torch
        raise WeightsError(f"{path}: not a readable weights file ({type(exc).__name__}: {str(exc)[:120]})") from None
    if not isinstance(blob, dict) or blob.get("format") != fmt:
        raise WeightsError(f"{path}: not a convoy weights file of format {fmt!r}")
    if blob.get("version") != version:
        raise WeightsError(f"{path}: weights format version {blob.get('version')!r}, this convoy reads {version}")
    if not isinstance(blob.get("state_dict"), dict) or not isinstance(blob.get("model"), str):
        raise WeightsError(f"{path}: weights file lacks a model name or state dict")
    return blob


def load_model(path: Path, expected: str | None = None) -> tuple[torch.nn.Module, dict[str, Any]]:
    """Build the network named in the weights file at ``path`` and load its weights (eval mode).

    ``expected`` (a registry name) makes a file of another model an error. Returns the module and the
    file's ``meta``. Every failure is a ``WeightsError`` naming the file and what did not fit.
    """
    blob = read_weights(path)
    name = blob["model"]
    if expected is not None and name != expected:
        raise WeightsError(f"{path}: holds weights of model {name!r}, expected {expected!r}")
    try:
        model = spec(name).build()
    except KeyError as exc:
        raise WeightsError(f"{path}: {exc.args[0]}") from None
    own = model.state_dict()
    state = blob["state_dict"]
    missing = sorted(set(own) - set(state))
    extra = sorted(set(state) - set(own))
    if missing or extra:
        what = f"missing {missing[:3]}" if missing else f"unexpected {extra[:3]}"
        raise WeightsError(f"{path}: state dict does not match model {name!r}: {what}")
    for key, tensor in own.items():
        if tuple(state[key].shape) != tuple(tensor.shape):
            raise WeightsError(
                f"{path}: {key} has shape {tuple(state[key].shape)}, model {name!r} needs {tuple(tensor.shape)}"
            )
    model.load_state_dict(state)
    model.eval()
    return model, dict(blob.get("meta") or {})
