"""Inference engines behind a detector: PyTorch and ONNX Runtime, both raw tensor in, raw tensor out.

A backend runs one network on a float32 NCHW batch in [0, 1] (RGB) and returns its raw output as
numpy; decoding is the detector's job, so both engines share it and agree to 1e-4. Both default to
one intra-op thread. The ONNX Runtime session also turns thread spinning off (intra- and inter-op):
a spinning worker burns a core between frames and starves the tracker and servo of the same robot.

The ONNX files themselves are made here too: :func:`onnx_for` finds the export of exactly one
``.pt`` (tagged with its digest) or makes it. torch, onnx and ONNX Runtime are imported by the
functions that use them, so running a current ``.onnx`` never imports torch.
"""

from __future__ import annotations

import copy
import os
import warnings
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import numpy as np

from convoy.files import atomic_path
from convoy.perception.models import spec
from convoy.perception.models.weights import WeightsError, file_digest, load_model

INPUT_NAME = "image"
OUTPUT_NAME = "raw"
OPSET = 17


class Backend(ABC):
    """Runs a network: ``run(batch (N, 3, H, W) float32) -> raw output (N, ...) float32``."""

    name: str

    @abstractmethod
    def run(self, batch: np.ndarray) -> np.ndarray: ...


def fold_batch_norm(model: Any) -> Any:
    """A copy of ``model`` (eval mode) with every conv → batch-norm pair folded into one conv.

    Same outputs to float rounding, one op fewer per layer; what ONNX Runtime does to the exported graph.
    """

    from torch import nn
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    model = copy.deepcopy(model).eval()
    for seq in model.modules():
        if not isinstance(seq, nn.Sequential):
            continue
        for i in range(len(seq) - 1):
            if isinstance(seq[i], nn.Conv2d) and isinstance(seq[i + 1], nn.BatchNorm2d):
                seq[i] = fuse_conv_bn_eval(seq[i], seq[i + 1])
                seq[i + 1] = nn.Identity()
    return model


class TorchBackend(Backend):
    """Runs a ``torch.nn.Module`` under ``inference_mode``; sets torch's thread count.

    For speed on the CPU the module is copied with batch norm folded into the convs and laid out
    channels-last (oneDNN's preferred layout: about 3× faster for ReducedYOLO at one thread); the
    caller's module is left as it was, so a training loop can evaluate through this backend.
    """

    name = "torch"

    def __init__(self, model: Any, threads: int = 1) -> None:
        import torch

        torch.set_num_threads(threads)
        self._torch = torch
        self.model = fold_batch_norm(model).to(memory_format=torch.channels_last)

    def run(self, batch: np.ndarray) -> np.ndarray:
        torch = self._torch
        x = torch.from_numpy(np.ascontiguousarray(batch, dtype=np.float32))
        if x.dim() == 4:
            x = x.contiguous(memory_format=torch.channels_last)
        with torch.inference_mode():
            return np.ascontiguousarray(self.model(x).numpy())


class OnnxBackend(Backend):
    """Runs an ``.onnx`` file in ONNX Runtime on the CPU with ``threads`` intra-op threads, no spinning."""

    name = "onnx"

    def __init__(self, path: Path, threads: int = 1) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        opts.add_session_config_entry("session.inter_op.allow_spinning", "0")
        opts.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for bad files
            raise WeightsError(f"{path}: not a loadable ONNX model ({type(exc).__name__}: {str(exc)[:160]})") from None
        inputs = self.session.get_inputs()
        if len(inputs) != 1:
            raise WeightsError(f"{path}: expected one input, the model has {len(inputs)}")
        self.input_name = inputs[0].name

    def run(self, batch: np.ndarray) -> np.ndarray:
        return self.session.run(None, {self.input_name: np.ascontiguousarray(batch, dtype=np.float32)})[0]


def export_onnx(model: Any, input_size: tuple[int, int], path: Path) -> Path:
    """Export a torch network to ONNX at ``path`` (dynamic batch, opset 17); returns ``path``.

    Written to a temporary file first and renamed, so a crash never leaves a half-written model.
    """
    import torch

    path = Path(path)
    w, h = input_size
    model = model.eval()
    with warnings.catch_warnings(), atomic_path(path) as tmp:  # per process: agents may export at once
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model,
            (torch.zeros(1, 3, h, w),),
            str(tmp),
            dynamo=False,
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
            opset_version=OPSET,
        )
    return path


def onnx_metadata(path: Path) -> dict[str, str]:
    """The ``convoy.*`` metadata of an ONNX file ({} when unreadable).

    Read through ONNX Runtime, not the ``onnx`` package: importing ``onnx`` holds the GIL for about a
    second, which would keep an agent that is loading its model from answering SIGTERM."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    try:
        session = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
    except Exception:  # unreadable: the caller re-exports or reports
        return {}
    return dict(session.get_modelmeta().custom_metadata_map)


def _cache_path(model_name: str, digest: str) -> Path:
    """Where the export of the ``.pt`` with that digest goes when its own folder is not writable."""
    return Path.home() / ".cache" / "convoy" / "onnx" / f"{model_name}-{digest[:16]}.onnx"


def export_for(pt_path: Path, model_name: str, onnx_path: Path | None = None) -> Path:
    """Export the ``.pt`` weights at ``pt_path`` to ONNX (tagged with the model name and the ``.pt``'s digest).

    Without ``onnx_path``: beside the ``.pt`` if that folder is writable, else in ``~/.cache/convoy/onnx``.
    """
    import onnx

    model, meta = load_model(pt_path, expected=model_name)
    digest = file_digest(pt_path)
    if onnx_path is None:
        onnx_path = pt_path.with_suffix(".onnx")
        if not os.access(onnx_path.parent, os.W_OK):
            onnx_path = _cache_path(model_name, digest)
    export_onnx(model, spec(model_name).input_size, onnx_path)
    proto = onnx.load(str(onnx_path))
    tags = [("convoy.model", model_name), ("convoy.source_sha256", digest)]
    if isinstance(meta.get("threshold"), (int, float)):
        tags.append(("convoy.threshold", repr(float(meta["threshold"]))))
    for key, value in tags:
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    with atomic_path(onnx_path) as tmp:  # per process: agents may export at once
        onnx.save(proto, str(tmp))
    return onnx_path


def onnx_for(pt_path: Path, model_name: str) -> Path:
    """An ONNX file exported from exactly ``pt_path``: the one beside it or in the cache if current, else a new export."""
    digest = file_digest(pt_path)
    for cand in (pt_path.with_suffix(".onnx"), _cache_path(model_name, digest)):
        if cand.is_file():
            meta = onnx_metadata(cand)
            if meta.get("convoy.source_sha256") == digest and meta.get("convoy.model") == model_name:
                return cand
    return export_for(pt_path, model_name)
