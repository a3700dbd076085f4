"""The paper's comparison (§VI, Table I) in one run: every detector by the accuracy protocol.

Each row is a detector with its weights (:class:`Row`; :func:`paper_rows` gives the paper's:
five VGG variants, TinyYOLOv2, ReducedYOLO, RROLO for n ∈ {3, 6, 9} frames and z ∈ {1, 2} layers,
MDPM and the model-free tracker standing for TLD). :func:`score_row` scores one row by the
protocol of :mod:`convoy.eval.protocol` (threshold fixed on a validation seed at P ≥ 0.95, then the
unseen test seeds: mean, worst seed), once on the detector's own boxes and once through a box
tracker behind it, and keeps the pooled test frames for the PR curves and for the Pearson
correlation of confidence with IoU over the frames with the robot in view and a prediction (the
true positives at threshold 0; the paper's argument for trusting the confidence). A row whose weights are missing or do not fit is an error naming the file; the others
are still scored. :func:`save_pr_curves` and :func:`save_confidence_iou` draw every row in one PNG each.
"""

from __future__ import annotations

import hashlib
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from convoy.eval.detection import tracker_factory
from convoy.eval.metrics import MIN_PRECISION, FrameOutcome, pr_curve
from convoy.eval.plots import pyplot, save_figure
from convoy.eval.protocol import TEST_SEEDS, VALIDATION_SEED, score_protocol
from convoy.files import atomic_path
from convoy.perception.detector import Detector, WeightsError, create
from convoy.perception.registry import DETECTORS
from convoy.perception.settings import DetectorSettings
from convoy.settings import ConfigError
from convoy.types import Box, Detection

PAPER_TABLE_I: dict[str, tuple[float, float, float, float, float, float]] = {
    "vgg16a": (0.80, 0.47, 0.78, 0.79, 1.68, 0.47),
    "vgg16b": (0.82, 0.39, 0.85, 0.73, 1.68, 0.61),
    "vgg16c": (0.80, 0.35, 0.88, 0.64, 1.68, 0.70),
    "vgg15": (0.71, 0.38, 0.65, 0.75, 1.83, 0.62),
    "vgg8": (0.61, 0.35, 0.55, 0.69, 2.58, 0.65),
    "tiny_yolov2": (0.86, 0.54, 0.96, 0.88, 0.91, 0.34),
    "reduced_yolo": (0.85, 0.50, 0.95, 0.86, 13.3, 0.40),
    "rrolo-n3-z1": (0.68, 0.53, 0.95, 0.64, 12.69, 0.15),
    "rrolo-n3-z2": (0.84, 0.54, 0.96, 0.83, 12.1, 0.09),
    "rrolo-n6-z1": (0.81, 0.53, 0.95, 0.80, 12.1, 0.11),
    "rrolo-n6-z2": (0.83, 0.54, 0.96, 0.82, 12.03, 0.11),
    "rrolo-n9-z1": (0.81, 0.53, 0.95, 0.80, 11.53, 0.09),
    "rrolo-n9-z2": (0.80, 0.50, 0.96, 0.79, 11.36, 0.14),
    "mdpm": (0.25, 0.16, 0.94, 0.26, 142.0, 0.193),
    "model_free": (0.57, 0.12, 1.00, 0.47, 66.04, 0.97),  # the paper's TLD row
}
"""The paper's Table I by row label: ACC, IoU, P, R, FPS (their i7, real data), LFR."""

SHIPPED = ("reduced_yolo", "mdpm", "model_free")
"""Rows that run with what the package ships (the others need trained weights files)."""


@dataclass(frozen=True)
class Row:
    """One row of the table: ``label`` (as in :data:`PAPER_TABLE_I`), the registry ``detector`` and
    its ``weights`` (``""``: the detector's default weights)."""

    label: str
    detector: str
    weights: str = ""


def paper_rows(weights_dir: Path) -> list[Row]:
    """The paper's rows, in its order; trained weights are ``weights_dir/<label>.pt``."""
    return [parse_row(label, weights_dir) for label in PAPER_TABLE_I]


_RROLO = re.compile(r"rrolo(-res)?-n(\d+)-z(\d+)")
"""``rrolo-nN-zZ``: the paper's RROLO; ``rrolo-res-nN-zZ``: its residual variant (a correction to ReducedYOLO's box)."""


def _detector_of(label: str) -> str:
    if label in DETECTORS:
        return label
    if _RROLO.fullmatch(label):
        return "rrolo"
    raise ConfigError(f"unknown row {label!r}: a detector ({', '.join(DETECTORS)}), rrolo-nN-zZ or rrolo-res-nN-zZ")


def weights_mismatch(row: Row, detector) -> str | None:
    """An error when an RROLO row's weights hold another history length, depth or head."""
    m = _RROLO.fullmatch(row.label)
    if m is None:
        return None
    want = (int(m[2]), int(m[3]), bool(m[1]))
    model = getattr(detector, "model", None)
    got = (getattr(detector, "steps", None), getattr(model, "layers", None), bool(getattr(model, "residual", False)))
    if got != want:

        def name(n, z, res):
            return f"{'residual ' if res else ''}RROLO n={n} z={z}"

        return f"WeightsError: {row.weights}: holds {name(*got)}, not the row's {name(*want)}"
    return None


def parse_row(text: str, weights_dir: Path) -> Row:
    """``LABEL`` or ``LABEL:WEIGHTS`` (``LABEL`` a detector name or ``rrolo-nN-zZ``) → a row."""
    label, _, weights = text.partition(":")
    label = label.strip()
    if not label:
        raise ConfigError(f"--row {text!r}: expected LABEL or LABEL:WEIGHTS")
    detector = _detector_of(label)
    if not weights and label not in SHIPPED:
        weights = str(weights_dir / f"{label}.pt")
    return Row(label, detector, weights)


def confidence_iou(frames: Sequence[FrameOutcome]) -> tuple[np.ndarray, np.ndarray]:
    """Confidence and IoU of every frame with the robot in view and a prediction at any confidence
    (the true positives at threshold 0, whatever their IoU)."""
    pairs = [(p.confidence, p.box.iou(t)) for t, p in frames if t is not None and p is not None]
    a = np.asarray(pairs, float).reshape(-1, 2)
    return a[:, 0], a[:, 1]


def pearson(x: np.ndarray, y: np.ndarray) -> float | None:
    """Pearson's r, or None with fewer than three pairs or no spread."""
    if len(x) < 3 or float(np.std(x)) == 0.0 or float(np.std(y)) == 0.0:
        return None
    return float(np.corrcoef(x, y)[0, 1])


def score_row(
    row: Row,
    root: Path,
    *,
    seeds: Sequence[int] = TEST_SEEDS,
    threshold_seed: int = VALIDATION_SEED,
    count: int = 1500,
    tracker: str | None = "kalman",
    log: Callable[[str], None] = lambda m: None,
    clock: Callable[[], float] = time.perf_counter,
    **rules: Any,
) -> tuple[dict, list[FrameOutcome]]:
    """The row's figures by the protocol (``"error"`` instead when its detector cannot be built),
    and its pooled test frames (the detector's own boxes). ``rules`` go to
    :func:`~convoy.eval.protocol.score_protocol` (``dont_care``, ``robot_free``, ``max_fire_rate``)."""
    t0 = clock()
    head = {"row": row.label, "detector": row.detector, "weights": row.weights}
    settings = DetectorSettings(name=row.detector, weights=row.weights, threads=1, confidence=0.0)
    try:
        detector = create(settings, Path.cwd())
    except (WeightsError, ConfigError, ValueError, OSError) as exc:
        return {**head, "error": f"{type(exc).__name__}: {exc}"}, []
    mismatch = weights_mismatch(row, detector)
    if mismatch:
        return {**head, "error": mismatch}, []
    frames: list[FrameOutcome] = []
    detector = Replay(detector)  # the tracked pass sees the plain pass's detections, not a second run
    say = lambda m: log(f"{row.label}: {m}")  # noqa: E731
    common = {"seeds": seeds, "threshold_seed": threshold_seed, "count": count, "log": say, **rules}
    try:
        plain = score_protocol(detector, root, frames_out=frames, **common)
        out = {**head, **_figures(plain)}
        if tracker:
            tracked = score_protocol(detector, root, tracker=tracker_factory(tracker), **common)
            # no fps: the detections are replayed, so the pass times the tracker alone
            fig = _figures(tracked)
            fig.pop("fps")
            fig["per_seed"] = [{k: v for k, v in p.items() if k != "fps"} for p in fig["per_seed"]]
            out["tracked"] = {"tracker": tracker, **fig}
    except Exception as exc:  # one row that fails while scoring is that row's error; the table goes on
        return {**head, "error": f"{type(exc).__name__} while scoring: {exc}"}, []
    conf, iou = confidence_iou(frames)
    r = pearson(conf, iou)
    out["confidence_iou"] = {"pearson_r": None if r is None else round(r, 3), "pairs": len(conf)}
    out["wall_s"] = round(clock() - t0, 1)
    return out, frames


class Replay(Detector):
    """A detector that remembers what ``inner`` found in each frame (by its time and its pixels), so
    that scoring a row again through a tracker costs the tracker alone. The frames of the second pass
    are the first's in the same order, so a stateful detector (RROLO, MDPM, the model-free tracker)
    is replayed exactly; a frame not seen before runs ``inner``."""

    def __init__(self, inner: Detector) -> None:
        self.inner = inner
        self.name, self.input_size = inner.name, inner.input_size
        self._seen: dict[tuple[float, bytes], list[Detection]] = {}
        self.misses = 0

    def reset(self) -> None:
        self.inner.reset()

    def detect(self, image: np.ndarray, t: float) -> list[Detection]:
        key = (float(t), hashlib.blake2b(np.ascontiguousarray(image).data, digest_size=16).digest())
        found = self._seen.get(key)
        if found is None:
            self.misses += 1
            found = self._seen[key] = list(self.inner.detect(image, t))
        return list(found)


def _figures(result: dict) -> dict:
    s = result["summary"]
    fps = [p["fps"] for p in result["per_seed"]]
    return {
        "threshold": result["threshold"],
        "summary": s,
        "fps": round(sum(fps) / len(fps), 1),
        "per_seed": result["per_seed"],
        "precision_met": s["precision"]["mean"] >= MIN_PRECISION,
    }


def markdown(rows: Sequence[dict]) -> str:
    """Table I: each row's mean (worst seed) figures, with the Kalman tracker behind it and the paper's
    († : the mean precision at the chosen threshold is below 0.95, which the rule could not reach)."""
    head = (
        "| row | ACC | IoU | P | R | LFR | FPS | + tracker IoU | + tracker LFR | conf–IoU r "
        "| paper ACC / IoU / P / R / FPS / LFR | wall s |\n|" + "---|" * 12
    )
    lines = [head]
    for r in rows:
        paper = PAPER_TABLE_I.get(r["row"])
        paper_txt = " / ".join(f"{v:.2f}" for v in paper[:4]) + f" / {paper[4]:g} / {paper[5]:.0%}" if paper else "–"
        if "error" in r:
            err = " ".join(r["error"].replace("|", "/").split())
            lines.append(f"| {r['row']} | error: {err} |" + " |" * 8 + f" {paper_txt} | |")
            continue
        s = r["summary"]

        def cell(summary: dict, m: str) -> str:
            v, w = summary[m]["mean"], summary[m]["worst"]
            return f"{v:.1%} ({w:.0%})" if m == "lfr" else f"{v:.2f} ({w:.2f})"

        t = r.get("tracked", {}).get("summary")
        ci = r["confidence_iou"]["pearson_r"]
        p_txt = cell(s, "precision") + ("" if r["precision_met"] else " †")
        lines.append(
            f"| {r['row']} | {cell(s, 'accuracy')} | {cell(s, 'iou')} | {p_txt} | {cell(s, 'recall')} "
            f"| {cell(s, 'lfr')} | {r['fps']:g} | {cell(t, 'iou') if t else '–'} | {cell(t, 'lfr') if t else '–'} "
            f"| {'–' if ci is None else f'{ci:.2f}'} | {paper_txt} | {r['wall_s']:g} |"
        )
    return "\n".join(lines)


def save_pr_curves(curves: dict[str, Sequence[FrameOutcome]], path: Path, title: str = "") -> Path:
    """Every row's precision–recall curve over its pooled test frames, in one PNG."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 5.0), dpi=120)
    for i, (label, frames) in enumerate(curves.items()):
        if not frames:
            continue
        c = pr_curve(frames)
        ax.plot(c.recall, c.precision, lw=1.3, color=plt.cm.tab20(i % 20), label=label)
    ax.axhline(MIN_PRECISION, color="grey", lw=0.8, ls="--")
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1.01), ylim=(0, 1.01))
    ax.grid(alpha=0.3)
    if any(curves.values()):
        ax.legend(loc="lower left", fontsize=7, ncol=2)
    ax.set_title(title or f"precision–recall over the test seeds (dashed: P = {MIN_PRECISION})", fontsize=9)
    return save_figure(plt, fig, path)


def save_confidence_iou(curves: dict[str, Sequence[FrameOutcome]], path: Path) -> Path:
    """Confidence against IoU for every row (frames with the robot in view and a prediction), one panel each."""
    plt = pyplot()
    labels = [k for k, v in curves.items() if v]
    n = max(1, len(labels))
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.7 * rows), dpi=110, squeeze=False)
    for ax in axes.flat[len(labels) :]:
        ax.axis("off")
    for ax, label in zip(axes.flat, labels, strict=False):
        conf, iou = confidence_iou(curves[label])
        ax.scatter(conf, iou, s=2, alpha=0.25, color="C0", rasterized=True)
        r = pearson(conf, iou)
        ax.set_title(f"{label}: r = {'–' if r is None else f'{r:.2f}'} (n = {len(conf)})", fontsize=8)
        ax.set(xlim=(0, 1), ylim=(0, 1))
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    fig.supxlabel("confidence", fontsize=9)
    fig.supylabel("IoU with the true box", fontsize=9)
    return save_figure(plt, fig, path)


def save_frames(frames: Sequence[FrameOutcome], path: Path) -> None:
    """A row's pooled frames as ``.npz`` (NaN rows for no truth or no prediction), so a resumed
    comparison draws its curves without scoring the row again."""
    nan4 = (math.nan,) * 4
    truth = np.array([nan4 if t is None else (t.cx, t.cy, t.w, t.h) for t, _ in frames], float).reshape(-1, 4)
    pred = np.array(
        [nan4 + (math.nan,) if p is None else (p.box.cx, p.box.cy, p.box.w, p.box.h, p.confidence) for _, p in frames],
        float,
    ).reshape(-1, 5)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:  # never a torn file behind a kept row
        np.savez_compressed(fh, truth=truth, pred=pred)


def load_frames(path: Path) -> list[FrameOutcome]:
    """The frames :func:`save_frames` wrote."""
    with np.load(path) as z:
        truth, pred = z["truth"], z["pred"]
    out: list[FrameOutcome] = []
    for t, p in zip(truth, pred, strict=True):
        tb = None if math.isnan(t[0]) else Box(*map(float, t))
        pd = None if math.isnan(p[0]) else Detection(Box(*map(float, p[:4])), float(p[4]))
        out.append((tb, pd))
    return out
