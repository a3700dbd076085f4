"""``convoy.files``: a file is replaced whole or not at all, and concurrent writers never share a temp file."""

from __future__ import annotations

import multiprocessing
from pathlib import Path

import pytest

from convoy.files import atomic_path, read_records, write_atomic


def test_write_atomic_writes_str_and_bytes_and_leaves_no_temp_file(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "manifest.json"
    write_atomic(target, "{}\n")
    assert target.read_text() == "{}\n"
    write_atomic(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in target.parent.iterdir()) == ["manifest.json"]


def test_a_failed_write_keeps_the_old_file(tmp_path: Path) -> None:
    target = tmp_path / "w.pt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash while writing")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["w.pt"]


def _writer(path: str, k: int) -> None:
    for _ in range(50):
        write_atomic(path, str(k) * 10000)


def test_concurrent_writers_each_leave_a_whole_file(tmp_path: Path) -> None:
    target = tmp_path / "model.onnx"
    ctx = multiprocessing.get_context("spawn")
    ps = [ctx.Process(target=_writer, args=(str(target), k)) for k in range(3)]
    for p in ps:
        p.start()
    for p in ps:
        p.join(timeout=60)
    assert [p.exitcode for p in ps] == [0, 0, 0]
    text = target.read_text()
    assert len(text) == 10000 and len(set(text)) == 1
    assert [p.name for p in tmp_path.iterdir()] == ["model.onnx"]


def test_appended_records_stop_at_a_torn_line_and_the_file_is_cut_there(tmp_path: Path) -> None:
    p = tmp_path / "r.jsonl"
    assert read_records(p, "k") == []
    p.write_text('{"k": 1}\n{"k": 2}\n{"k": 3')  # killed while writing the third
    assert read_records(p, "k") == [{"k": 1}, {"k": 2}]
    assert p.read_text() == '{"k": 1}\n{"k": 2}\n'
    p.write_text('{"k": 1}\n[1, 2]\n{"k": 3}\n')
    assert read_records(p, "k") == [{"k": 1}] and p.read_text() == '{"k": 1}\n'
    p.write_text('{"k": 1}\n{"other": 2}\n')
    assert read_records(p, "k") == [{"k": 1}]
