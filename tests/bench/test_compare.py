"""``convoy compare``: Table I over the accuracy protocol; bad weights make one row an error, not the table."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from convoy.bench.compare import (
    PAPER_TABLE_I,
    Row,
    load_frames,
    paper_rows,
    parse_row,
    pearson,
    save_frames,
    weights_mismatch,
)
from convoy.settings import ConfigError
from convoy.types import Box, Detection
from tests.conftest import ROOT, run_convoy


def test_the_paper_rows_are_table_i_in_order_with_trained_weights_from_the_weights_dir(tmp_path: Path) -> None:
    rows = paper_rows(tmp_path)
    assert [r.label for r in rows] == list(PAPER_TABLE_I)
    assert len(rows) == 15 and {r.detector for r in rows if r.label.startswith("rrolo-")} == {"rrolo"}
    by = {r.label: r for r in rows}
    assert by["reduced_yolo"].weights == "" and by["mdpm"].weights == ""  # what the package ships
    assert by["rrolo-n6-z2"].weights == str(tmp_path / "rrolo-n6-z2.pt")


def test_rows_parse_with_and_without_weights(tmp_path: Path) -> None:
    assert parse_row("vgg8", tmp_path) == Row("vgg8", "vgg8", str(tmp_path / "vgg8.pt"))
    assert parse_row("rrolo-n9-z1:/w/x.pt", tmp_path) == Row("rrolo-n9-z1", "rrolo", "/w/x.pt")
    assert parse_row("reduced_yolo", tmp_path) == Row("reduced_yolo", "reduced_yolo", "")
    assert parse_row("rrolo-res-n3-z1", tmp_path) == Row(
        "rrolo-res-n3-z1", "rrolo", str(tmp_path / "rrolo-res-n3-z1.pt")
    )
    for bad in ("yolo9", "rrolo-3-1", "rrolo-n3", "rrolo-resid-n3-z1"):
        with pytest.raises(ConfigError, match=f"unknown row '{bad}'"):
            parse_row(bad, tmp_path)


def test_an_rrolo_row_refuses_weights_of_another_length_depth_or_head() -> None:
    def det(n, z, residual):
        return SimpleNamespace(steps=n, model=SimpleNamespace(layers=z, residual=residual))

    assert weights_mismatch(Row("rrolo-n3-z1", "rrolo", "a.pt"), det(3, 1, False)) is None
    assert weights_mismatch(Row("rrolo-res-n3-z1", "rrolo", "b.pt"), det(3, 1, True)) is None
    assert weights_mismatch(Row("rrolo-res-n3-z1", "rrolo", "a.pt"), det(3, 1, False)) == (
        "WeightsError: a.pt: holds RROLO n=3 z=1, not the row's residual RROLO n=3 z=1"
    )
    assert "holds residual RROLO n=6 z=2, not the row's RROLO n=3 z=1" in weights_mismatch(
        Row("rrolo-n3-z1", "rrolo", "b.pt"), det(6, 2, True)
    )
    assert weights_mismatch(Row("reduced_yolo", "reduced_yolo"), det(3, 1, False)) is None


def test_frames_round_trip_and_pearson(tmp_path: Path) -> None:
    frames = [
        (Box(0.5, 0.5, 0.2, 0.1), Detection(Box(0.52, 0.5, 0.2, 0.1), 0.9)),
        (None, Detection(Box(0.1, 0.1, 0.05, 0.05), 0.2)),
        (Box(0.3, 0.4, 0.1, 0.1), None),
        (None, None),
    ]
    save_frames(frames, tmp_path / "f.npz")
    back = load_frames(tmp_path / "f.npz")
    assert [(t is None, p is None) for t, p in back] == [(False, False), (True, False), (False, True), (True, True)]
    assert back[0][1].confidence == pytest.approx(0.9) and back[0][0].cx == pytest.approx(0.5)
    x = np.array([0.1, 0.5, 0.9, 0.7])
    assert pearson(x, 2 * x + 1) == pytest.approx(1.0) and pearson(x, -x) == pytest.approx(-1.0)
    assert pearson(x[:2], x[:2]) is None and pearson(np.ones(4), x) is None


def test_one_command_scores_the_rows_keeps_going_past_bad_weights_and_resumes(tmp_path: Path) -> None:
    """A missing and a mismatched weights file are their rows' errors naming the file; the good row
    is scored alone and through the tracker, the table, JSON and both PNGs are written, the command
    exits 1, and the same command again scores nothing anew."""
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    args = (
        "compare",
        "--row",
        "reduced_yolo",
        "--row",
        f"tiny_yolov2:{ROOT / 'robots/weights/reduced_yolo.pt'}",
        "--row",
        f"vgg8:{junk}",
        "--row",
        "rrolo-n3-z2",
        "--weights-dir",
        str(tmp_path / "none-here"),
        "--seeds",
        "3000",
        "--count",
        "150",
        "--cache",
        str(tmp_path / "cache"),
        "--out",
        str(tmp_path / "out"),
        "--speed-seconds",
        "0",
        "--format",
        "json",
    )
    out = run_convoy(*args, timeout=400)
    assert out.returncode == 1, out.stderr[-2000:]
    result = json.loads(out.stdout)
    rows = {r["row"]: r for r in result["rows"]}
    assert list(rows) == ["reduced_yolo", "tiny_yolov2", "vgg8", "rrolo-n3-z2"]
    assert (
        "reduced_yolo.pt" in rows["tiny_yolov2"]["error"] and "expected 'tiny_yolov2'" in rows["tiny_yolov2"]["error"]
    )
    assert str(junk) in rows["vgg8"]["error"]
    assert str(tmp_path / "none-here" / "rrolo-n3-z2.pt") in rows["rrolo-n3-z2"]["error"]
    good = rows["reduced_yolo"]
    assert good["summary"]["precision"]["mean"] > 0.9 and good["summary"]["iou"]["mean"] > 0.5
    assert good["tracked"]["tracker"] == "kalman" and good["tracked"]["summary"]["iou"]["mean"] > 0.5
    assert good["confidence_iou"]["pairs"] > 100 and good["confidence_iou"]["pearson_r"] > 0.2
    assert good["fps"] > 0 and result["summary"]["errors"] == 3
    o = tmp_path / "out"
    table = (o / "table.md").read_text()
    assert "| reduced_yolo |" in table and "0.85 / 0.50 / 0.95 / 0.86 / 13.3 / 40%" in table  # beside the paper's
    assert "error: WeightsError" in table
    widths = {line.count("|") for line in table.split("\n\n")[0].splitlines()}
    assert widths == {13}, widths  # every row, error rows too, has the header's twelve cells
    for png in ("pr-curves.png", "confidence-iou.png"):
        assert (o / png).stat().st_size > 5_000
    with (o / "rows.jsonl").open("a") as fh:
        fh.write('{"key": {"row": "vgg')  # a kill while writing the next row
    again = run_convoy(*args, timeout=120)
    assert again.returncode == 1
    assert again.stderr.count("done before, kept") == 1 and "seed 3000" not in again.stderr  # errors tried again
    assert json.loads(again.stdout)["rows"] == result["rows"]
    assert (o / "rows.jsonl").read_text().count("\n") == 1 and (o / "rows.jsonl").read_text().endswith("\n")


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (("--row", "yolo9"), "unknown row 'yolo9'"),
        (("--row", "vgg8", "--row", "vgg8"), "each row once"),
        (("--seeds", "200"), "--threshold-seed 200 is one of the test --seeds"),
        (("--count", "10"), "--count must be ≥ 150"),
        (("--max-fire-rate", "0.05"), "--robot-free and --max-fire-rate go together"),
    ],
)
def test_bad_usage_is_one_line_and_exit_2(tmp_path: Path, extra: tuple[str, ...], message: str) -> None:
    out = run_convoy("compare", "--out", str(tmp_path), *extra, timeout=60)
    assert out.returncode == 2 and message in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_replay_runs_the_detector_once_per_frame_and_gives_the_same_boxes_again() -> None:
    from convoy.bench.compare import Replay
    from convoy.perception.detector import Detector

    class Counting(Detector):
        """Stateful: its box depends on how many frames it has seen since the last reset."""

        name, input_size = "counting", (0, 0)

        def __init__(self) -> None:
            self.calls, self.n = 0, 0

        def reset(self) -> None:
            self.n = 0

        def detect(self, image, t):
            self.calls += 1
            self.n += 1
            return [Detection(Box(0.5, 0.5, 0.01 * self.n, 0.1), 0.5)]

    inner = Counting()
    replay = Replay(inner)
    frames = [np.full((4, 4, 3), k, np.uint8) for k in range(5)]
    first = [replay.detect(f, k / 15) for k, f in enumerate(frames)]
    replay.reset()
    again = [replay.detect(f, k / 15) for k, f in enumerate(frames)]
    assert again == first and inner.calls == 5 and replay.misses == 5
    replay.detect(frames[0], 9.0)  # another time is another frame: the detector runs
    assert inner.calls == 6
