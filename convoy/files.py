"""Files convoy writes whole or not at all, and the files it ships.

:func:`atomic_path` and :func:`write_atomic` write beside the target and ``os.replace`` onto it (atomic
on one file system), through a temporary name carrying the process id and a random token, so
concurrent writers (agents exporting one ONNX model at start-up) never share a temporary file.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """A temporary path to write; renamed onto ``path`` (folder created) if the block ends without error."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_atomic(path: Path | str, data: bytes | str) -> None:
    """Write ``data`` (``str`` as UTF-8) so that a reader sees the old file or the whole new one."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)


def shipped(name: str) -> Path:
    """The shipped folder ``name`` (``"robots"``, with ``weights/``, or ``"topology"``).

    An installed wheel holds it as package data, ``convoy/_shipped/<name>`` (mapped by ``setup.py``);
    a source checkout (editable install or ``PYTHONPATH``) has it beside the ``convoy`` package.
    """
    installed = Path(__file__).resolve().parent / "_shipped" / name
    return installed if installed.is_dir() else Path(__file__).resolve().parent.parent / name
