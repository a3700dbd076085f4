"""Inference engines behind a detector: PyTorch and ONNX Runtime, both raw tensor in, raw tensor out.

A backend runs one network on a float32 NCHW batch in [0, 1] (RGB) and returns its raw output as
numpy; decoding is the detector's job, so both engines share it and agree to 1e-4. Both default to
one intra-op thread. The ONNX Runtime session also turns thread spinning off (intra- and inter-op):
a spinning worker burns a core between frames and starves the tracker and servo of the same robot.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import numpy as np

from convoy.files import atomic_path
from convoy.perception.detector import WeightsError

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
    import copy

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
        self.input_shape = tuple(inputs[0].shape)
        self.path = Path(path)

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
