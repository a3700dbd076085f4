"""Dataset readers: YOLO directories, COCO JSON, the paper's layout, MOTChallenge; clear errors on bad files."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from convoy.data import mot, otb
from convoy.data.coco import read_coco
from convoy.data.reader import detect_format, read_dataset
from convoy.data.sample import DatasetError
from convoy.data.yolo import format_label, parse_label_line, read_yolo_dir
from convoy.types import Box


def _jpeg(path: Path, w: int = 64, h: int = 48) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((h, w, 3), 100, np.uint8))


def _yolo(root: Path, labels: dict[str, str]) -> Path:
    for stem, text in labels.items():
        _jpeg(root / "images" / f"{stem}.jpg")
        (root / "labels").mkdir(parents=True, exist_ok=True)
        (root / "labels" / f"{stem}.txt").write_text(text)
    return root


def test_yolo_dir_reads_boxes_and_negatives(tmp_path):
    root = _yolo(tmp_path, {"a": "0 0.5 0.5 0.2 0.1\n", "b": "", "c": "0 0.1 0.2 0.1 0.1\n0 0.6 0.6 0.4 0.4\n"})
    samples = read_yolo_dir(root)
    assert [s.image.name for s in samples] == ["a.jpg", "b.jpg", "c.jpg"]
    assert samples[0].boxes == (Box(0.5, 0.5, 0.2, 0.1),)
    assert samples[1].boxes == () and samples[1].truth is None
    assert samples[2].truth == Box(0.6, 0.6, 0.4, 0.4)  # the largest box is the single target
    assert detect_format(root) == "yolo"


def test_class_1_is_a_dont_care_robot_that_is_no_truth(tmp_path):
    root = _yolo(tmp_path, {"a": "1 0.02 0.5 0.04 0.2\n", "b": "0 0.5 0.5 0.2 0.1\n1 0.98 0.5 0.04 0.2\n"})
    a, b = read_yolo_dir(root)
    assert a.boxes == () and a.truth is None and a.dont_care == (Box(0.02, 0.5, 0.04, 0.2),)
    assert b.truth == Box(0.5, 0.5, 0.2, 0.1) and b.dont_care == (Box(0.98, 0.5, 0.04, 0.2),)


@pytest.mark.parametrize(
    "line, message",
    [
        ("0 0.5 0.5 0.2", "expected 'class cx cy w h'"),
        ("0 0.5 0.5 0.2 0.1 7", "expected 'class cx cy w h'"),
        ("x 0.5 0.5 0.2 0.1", "integer class and four numbers"),
        ("0 0.5 0.5 abc 0.1", "integer class and four numbers"),
        ("3 0.5 0.5 0.2 0.1", "class 3 is not one of"),
        ("0 1.5 0.5 0.2 0.1", "normalised to"),
        ("0 0.5 0.5 0 0.1", "w, h > 0"),
        ("0 nan 0.5 0.2 0.1", "normalised to"),
    ],
)
def test_malformed_label_lines_name_file_and_line(tmp_path, line, message):
    root = _yolo(tmp_path, {"ok": "0 0.5 0.5 0.2 0.1\n", "bad": f"0 0.5 0.5 0.2 0.1\n{line}\n"})
    with pytest.raises(DatasetError, match=rf"labels/bad\.txt:2: .*{message}"):
        read_yolo_dir(root)


def test_missing_label_file_is_an_error(tmp_path):
    root = _yolo(tmp_path, {"a": ""})
    _jpeg(root / "images" / "orphan.jpg")
    with pytest.raises(DatasetError, match=r"orphan\.txt: label file missing for orphan\.jpg"):
        read_yolo_dir(root)


def test_label_lines_round_trip():
    boxes = [Box(0.25, 0.5, 0.125, 0.0625)]
    assert parse_label_line(format_label(boxes).strip(), "x") == boxes[0]


def test_yolo_sequences_come_from_the_manifest(tmp_path):
    root = _yolo(tmp_path, {"fp1-000_00001": "", "fp1-000_00002": "", "fp1-001_00001": ""})
    assert {s.sequence for s in read_yolo_dir(root)} == {""}
    (root / "manifest.json").write_text(json.dumps({"sequences": True}))
    samples = read_yolo_dir(root)
    assert [(s.sequence, s.frame) for s in samples] == [("fp1-000", 1), ("fp1-000", 2), ("fp1-001", 1)]


def test_coco_json(tmp_path):
    _jpeg(tmp_path / "im" / "a.jpg", 200, 100)
    _jpeg(tmp_path / "im" / "b.jpg", 200, 100)
    doc = {
        "images": [
            {"id": 1, "file_name": "im/a.jpg", "width": 200, "height": 100},
            {"id": 2, "file_name": "im/b.jpg", "width": 200, "height": 100},
        ],
        "annotations": [
            {"image_id": 1, "bbox": [20, 10, 40, 30], "category_id": 5},
            {"image_id": 1, "bbox": [0, 0, 10, 10], "category_id": 6},
        ],
        "categories": [{"id": 5, "name": "robot"}, {"id": 6, "name": "diver"}],
    }
    path = tmp_path / "ann.json"
    path.write_text(json.dumps(doc))
    samples = read_coco(path, category="robot")
    b = samples[0].boxes[0]
    assert (b.cx, b.cy, b.w, b.h) == pytest.approx((0.2, 0.25, 0.2, 0.3))
    assert samples[1].boxes == ()
    assert len(read_coco(path)[0].boxes) == 2
    assert detect_format(path) == "coco"
    with pytest.raises(DatasetError, match="no category 'fish'"):
        read_coco(path, category="fish")
    doc["annotations"][0]["image_id"] = 9
    path.write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match=r"ann\.json: annotations\[0\] refers to unknown image_id 9"):
        read_coco(path)


@pytest.mark.parametrize(
    "lines, expected",
    [
        (["20,12,40,24", "0,0,0,0"], [Box(0.625, 0.5, 0.625, 0.5), None]),  # integer pixels x1,y1,w,h
        (["20\t12\t40\t24", "0 0 0 0"], [Box(0.625, 0.5, 0.625, 0.5), None]),  # tab / space separated
        (["0.5,0.25,0.5,0.25", "0,0,0,0"], [Box(0.5, 0.25, 0.5, 0.25), None]),  # normalised cx,cy,w,h
    ],
)
def test_paper_layout_both_conventions(tmp_path, lines, expected):
    seq = tmp_path / "GOPR0005"
    for i in range(2):
        _jpeg(seq / "img" / f"{i + 1:04d}.jpg")
    (seq / "groundtruth_rect.txt").write_text("\n".join(lines) + "\n")
    samples = otb.read_otb(tmp_path)
    assert detect_format(tmp_path) == "otb"
    assert [s.frame for s in samples] == [1, 2] and samples[0].sequence == "GOPR0005"
    for s, e in zip(samples, expected, strict=True):
        if e is None:
            assert s.boxes == ()
        else:
            assert s.boxes[0].cx == pytest.approx(e.cx) and s.boxes[0].w == pytest.approx(e.w)


def test_paper_layout_bad_line_is_named(tmp_path):
    seq = tmp_path / "S"
    _jpeg(seq / "img" / "0001.jpg")
    (seq / "groundtruth_rect.txt").write_text("1,2,3\n")
    with pytest.raises(DatasetError, match=r"groundtruth_rect\.txt:1: expected four numbers"):
        otb.read_otb(tmp_path)


def test_mot_round_trip(tmp_path):
    ok, buf = cv2.imencode(".jpg", np.zeros((48, 64, 3), np.uint8))
    frames = [(buf.tobytes(), Box(0.5, 0.5, 0.25, 0.5), 0.9), (buf.tobytes(), None, 0.0)]
    mot.write_sequence(tmp_path / "seq-a", frames, (64, 48), 15.0)
    samples = read_dataset(tmp_path)
    assert detect_format(tmp_path) == "mot"
    assert [s.frame for s in samples] == [1, 2]
    assert samples[0].boxes[0].w == pytest.approx(0.25) and samples[1].boxes == ()
    assert "frameRate=15" in (tmp_path / "seq-a" / "seqinfo.ini").read_text()


def test_unknown_layout_is_an_error(tmp_path):
    (tmp_path / "stuff").mkdir()
    with pytest.raises(DatasetError, match="not a dataset I can read"):
        read_dataset(tmp_path)


def test_mask_pairs_give_the_mask_extent(tmp_path):
    _jpeg(tmp_path / "a_.jpg", 100, 50)
    _jpeg(tmp_path / "b_.jpg", 100, 50)
    mask = np.zeros((50, 100), np.uint8)
    mask[10:20, 30:80] = 255
    cv2.imwrite(str(tmp_path / "a_robot_mask.bmp"), mask)
    cv2.imwrite(str(tmp_path / "b_robot_mask.bmp"), np.zeros((50, 100), np.uint8))
    assert detect_format(tmp_path) == "masks"
    a, b = read_dataset(tmp_path)
    assert a.boxes[0].xyxy() == pytest.approx((0.3, 0.2, 0.8, 0.4)) and b.boxes == ()


def test_the_real_photographs_read_as_masks():
    root = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real-robots"
    if not root.is_dir():
        pytest.skip("../shared/data/real-robots is absent")
    samples = read_dataset(root)
    assert [s.image.name for s in samples] == ["d_r_47_.jpg", "n_l_52_.jpg"]
    assert all(len(s.boxes) == 1 and 0 < s.boxes[0].area < 1 for s in samples)
