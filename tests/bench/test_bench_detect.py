"""``convoy bench detect`` prints one row per model and backend with the promised keys."""

from __future__ import annotations

import json

from convoy.cli.main import main


def test_bench_rows(capsys):
    assert (
        main(
            ["bench", "detect", "--format", "json", "--models", "reduced_yolo", "--seconds", "0.05", "--min-runs", "3"]
        )
        == 0
    )
    rows = json.loads(capsys.readouterr().out)
    assert [(r["model"], r["backend"]) for r in rows] == [("reduced_yolo", "onnx"), ("reduced_yolo", "torch")]
    for r in rows:
        assert {"model", "backend", "threads", "input", "fps", "p50_ms", "p99_ms"} <= set(r)
        assert r["threads"] == 1 and r["input"] == "416x416" and r["fps"] > 0 and r["p99_ms"] >= r["p50_ms"]
