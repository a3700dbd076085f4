"""Files convoy writes whole or not at all, and the files it ships.

:func:`atomic_path` and :func:`write_atomic` write beside the target and ``os.replace`` onto it (atomic
on one file system), through a temporary name carrying the process id and a random token, so
concurrent writers (agents exporting one ONNX model at start-up) never share a temporary file.
:func:`read_records` reads a file of JSON lines that is only ever appended to, cutting off a line
torn by a kill while writing.
"""

from __future__ import annotations

import json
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


def read_records(path: Path, key: str) -> list[dict]:
    """The JSON-object lines of ``path`` (none if it is absent) that carry ``key``, up to the first
    line that is torn, not an object or without ``key``; the file is cut there, so what is appended
    next starts on a clean line."""
    if not path.is_file():
        return []
    data = path.read_bytes()
    out, good = [], 0
    for line in data.splitlines(keepends=True):
        try:
            rec = json.loads(line)
        except ValueError:
            break
        if not line.endswith(b"\n") or not isinstance(rec, dict) or key not in rec:
            break
        out.append(rec)
        good += len(line)
    if good != len(data):
        with path.open("r+b") as fh:
            fh.truncate(good)
    return out
