"""The MOTChallenge layout, for first-person sequences: ``<seq>/img1/%06d.jpg``, ``gt/gt.txt``, ``seqinfo.ini``.

``gt.txt`` lines: ``frame, id, left, top, width, height, 1, 1, visibility`` in pixels (1-based
frames), one line per frame in which the robot is visible; frames without a line have no robot.
"""

from __future__ import annotations

import configparser
from pathlib import Path

from convoy.data.sample import DatasetError, Sample
from convoy.types import Box


def write_sequence(
    seq_dir: Path, frames: list[tuple[bytes, Box | None, float]], size: tuple[int, int], fps: float
) -> None:
    """Write JPEG frames with (box or None, visible fraction) as one MOTChallenge sequence."""
    seq_dir = Path(seq_dir)
    (seq_dir / "img1").mkdir(parents=True, exist_ok=True)
    (seq_dir / "gt").mkdir(exist_ok=True)
    w, h = size
    lines = []
    for i, (jpeg, box, vis) in enumerate(frames):
        (seq_dir / "img1" / f"{i + 1:06d}.jpg").write_bytes(jpeg)
        if box is not None:
            x0, y0, x1, y1 = box.xyxy()
            lines.append(f"{i + 1},1,{x0 * w:.2f},{y0 * h:.2f},{(x1 - x0) * w:.2f},{(y1 - y0) * h:.2f},1,1,{vis:.3f}")
    (seq_dir / "gt" / "gt.txt").write_text("\n".join(lines) + ("\n" if lines else ""))
    (seq_dir / "seqinfo.ini").write_text(
        "[Sequence]\n"
        f"name={seq_dir.name}\nimDir=img1\nframeRate={fps:g}\nseqLength={len(frames)}\n"
        f"imWidth={w}\nimHeight={h}\nimExt=.jpg\n"
    )


def read_sequence(seq_dir: Path) -> list[Sample]:
    """The frames of one MOTChallenge sequence with their boxes (normalised)."""

    seq_dir = Path(seq_dir)
    ini = seq_dir / "seqinfo.ini"
    cp = configparser.ConfigParser()
    if not cp.read(ini):
        raise DatasetError(f"{ini}: missing or unreadable")
    try:
        s = cp["Sequence"]
        n, w, h = int(s["seqLength"]), int(s["imWidth"]), int(s["imHeight"])
        im_dir, ext = s.get("imDir", "img1"), s.get("imExt", ".jpg")
    except (KeyError, ValueError):
        raise DatasetError(f"{ini}: [Sequence] needs seqLength, imWidth, imHeight") from None
    boxes: dict[int, list[Box]] = {}
    gt = seq_dir / "gt" / "gt.txt"
    for i, line in enumerate(gt.read_text().splitlines() if gt.is_file() else []):
        if not line.strip():
            continue
        parts = line.split(",")
        try:
            frame = int(parts[0])
            left, top, bw, bh = (float(p) for p in parts[2:6])
        except (IndexError, ValueError):
            raise DatasetError(f"{gt}:{i + 1}: expected 'frame,id,left,top,width,height,...', got {line!r}") from None
        if not 1 <= frame <= n:
            raise DatasetError(f"{gt}:{i + 1}: frame {frame} outside 1..{n}")
        boxes.setdefault(frame, []).append(Box.from_xyxy(left / w, top / h, (left + bw) / w, (top + bh) / h).clipped())
    return [
        Sample(seq_dir / im_dir / f"{k:06d}{ext}", tuple(boxes.get(k, ())), seq_dir.name, k) for k in range(1, n + 1)
    ]
