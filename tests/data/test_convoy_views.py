from __future__ import annotations

import json

from convoy.data.convoy_views import generate_convoy_views
from convoy.data.yolo import read_yolo_dir


def test_convoy_views_label_every_visible_robot(tmp_path) -> None:
    m = generate_convoy_views(60, seed=1, out=tmp_path / "cv", every=3)
    assert m["images"] == 60 and json.loads((tmp_path / "cv" / "manifest.json").read_text())["kind"] == "convoy"
    samples = read_yolo_dir(tmp_path / "cv")
    assert len(samples) == 60
    counts = [len(s.boxes) for s in samples]
    assert max(counts) >= 2, counts  # followers further back see the robot ahead and the chain beyond it
    assert sum(c > 0 for c in counts) >= 50
