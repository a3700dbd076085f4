"""Files convoy writes and files it ships.

Written files a reader must never see half-written (weights, checkpoints, ONNX models, manifests,
JSON results) go through :func:`atomic_path` or :func:`write_atomic`. Everything is written to a temporary file beside the target and renamed onto it with ``os.replace``
(atomic on one file system). The temporary name carries the process id and a random token, so
several processes (agents exporting the same ONNX model at start-up) or threads writing the same
target never write into one another's temporary file; the last rename wins, and each rename puts
a whole file in place.

:func:`shipped` finds the data shipped with convoy (robot TOMLs, detector weights, topologies) in a
source checkout and in an installed wheel alike.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed onto ``path`` when the block ends without error.

    The parent folder is created. On an exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_atomic(path: Path | str, data: bytes | str) -> None:
    """Write ``data`` (``str`` as UTF-8) to ``path`` so that a reader sees the old file or the whole new one."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)


def shipped(name: str) -> Path:
    """The folder ``name`` (``"robots"``, with ``weights/``, or ``"topology"``) shipped with convoy.

    An installed wheel holds them as package data in ``convoy/_shipped/<name>`` (``setup.py`` maps
    the repository's folders there; nothing is copied in git); a source checkout (an editable
    install, or ``PYTHONPATH``) uses its own ``<name>/`` beside the ``convoy`` package.
    """
    installed = Path(__file__).resolve().parent / "_shipped" / name
    return installed if installed.is_dir() else Path(__file__).resolve().parent.parent / name
