"""What a result depends on, as digests: the convoy code and the weights files a detector loads.

A resumable run (``convoy sweep``, ``convoy compare``) keeps a finished result only while these are
unchanged, so a result is never reused after the code or the weights changed under it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
from pathlib import Path

from convoy.perception.detector import WeightsError, resolve_weights
from convoy.perception.models.weights import file_digest as sha256_of_file
from convoy.perception.settings import DetectorSettings

LOADS: dict[str, tuple[str, ...]] = {"model_free": ("reduced_yolo",), "rrolo": ("rrolo", "reduced_yolo")}
"""The weights each detector loads, by detector name (the others load their own, MDPM its learnt
``mdpm.json``): the model-free tracker is re-initialised by ReducedYOLO, RROLO runs on ReducedYOLO's features."""


def file_digest(path: Path) -> str:
    """sha256 of a file's bytes (cached while its size and modification time stay the same)."""
    st = path.stat()
    return _digest(path.resolve(), st.st_mtime_ns, st.st_size)


@functools.cache
def _digest(path: Path, mtime_ns: int, size: int) -> str:
    return sha256_of_file(path)


PACKAGE = Path(__file__).resolve().parent.parent

ABOVE_RUNS = ("shore", "cli")
"""The sub-packages above every runner of a result in the layer order (README, "Architecture";
``tests/test_layers.py`` fails on any import of them from below), so no result can depend on them."""


@functools.cache
def code_digest(root: Path = PACKAGE) -> str:
    """sha256 over the modules of the convoy package at ``root`` that a result can run (names and
    contents): all but :data:`ABOVE_RUNS`, so a change to the command line or the shore station
    keeps finished cells and rows, and a change to anything they run does not."""
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        rel = f.relative_to(root)
        if rel.parts[0] not in ABOVE_RUNS:
            h.update(rel.as_posix().encode() + b"\0" + bytes.fromhex(file_digest(f)))
    return h.hexdigest()


def weights_digest(settings: DetectorSettings, base_dir: Path) -> str:
    """sha256 over the weights files ``settings`` would load from ``base_dir`` (a file that cannot be
    found enters as its error, so finding it later changes the digest)."""
    h = hashlib.sha256()
    for name in LOADS.get(settings.name, (settings.name,)):
        own = name == settings.name or settings.name == "model_free"  # model_free's weights are ReducedYOLO's
        s = dataclasses.replace(settings, name=name, weights=settings.weights if own else "")
        try:
            h.update(file_digest(resolve_weights(s, base_dir)).encode())
        except (WeightsError, OSError) as exc:
            h.update(f"{name}: {exc}".encode())
    return h.hexdigest()
