"""MDPM: the mixed-domain periodic-motion tracker (Islam & Sattar, ICRA 2017), the paper's §IV-D.

A model-free detector of something that flaps at a known frequency. Reimplemented from the
published description (the paper's §IV-D and ``notes/paper-code.md`` §7), not from IRVLab's code:

1. **Grid.** Each frame is resized to ``work_size`` and cut into square cells of ``cell_px``; a
   cell's observation is the mean of a per-pixel map in [0, 1]: the grayscale intensity
   (``mask = "gray"``), an HSV in-range colour mask (``mask = "hsv"``, the original's flipper
   colours), or a colour model learnt from labelled training frames (``mask = "learnt"``:
   P(robot | HSV colour) from histograms of the pixels inside and outside the labelled boxes,
   :class:`ColourModel`, fitted by ``convoy train --model mdpm``), after a 3×3 box blur.
2. **Volume.** The last ``window`` observations of every cell, with their timestamps.
3. **HMM pruning.** ``sequences`` candidate motion directions (paths of cells over time) start at the
   cells with the strongest evidence (for gray, the deviation from the window mean; for hsv, the
   mask fraction). Each frame, every path moves greedily to the cell maximising the transition
   likelihood (isotropic Gaussian around its last cell, ``transition_sigma`` cells) times the
   emission likelihood (1 − ε for the ``top_cells`` strongest cells now, ε otherwise); with
   probability ``replace_prob`` a new state is replaced by a current top cell, so paths keep
   exploring.
4. **Frequency validation.** Once the window is full, each path's signal (its cells' observations
   over the window) is transformed by a DFT (mean removed, optional Hann window); the mean
   amplitude over the bins in ``band_hz`` — with the bin frequencies from the frames' real
   timestamps, or ``fps`` if they are degenerate — must reach ``min_amplitude`` (in the map's units:
   0.1 = a 10 % swing, the original's threshold of 200 raw units at T = 15).
5. **Box.** The last cells of the accepted paths are clustered greedily (``cluster_px``, running
   mean); the largest cluster gives the box (its cells' extent plus ``margin_px``). None accepted →
   no detection.

The paper found the Aqua's flipper signature weak and irregular (its Table III: IoU 0.25, recall
0.26, but a low localisation failure rate and the highest FPS); this implementation is the
baseline, fps-parameterised so it works at any camera rate. A robot TOML names it ``mdpm``.

Weights file (``mdpm.json``, ``format = "convoy-mdpm"``, ``version = 1``; JSON, no code)::

    {"format", "version", "model": "mdpm", "settings": {MDPMSettings keys it sets},
     "colour": {"bins": [h, s, v], "posterior": [h·s·v values in [0, 1], row-major]}, "meta": {...}}
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from convoy.files import write_atomic
from convoy.perception.detector import Detector, default_weights_candidates, resolve_weights
from convoy.perception.models.weights import WeightsError
from convoy.perception.registry import DETECTORS
from convoy.perception.settings import DetectorSettings
from convoy.settings import ConfigError, build, setting
from convoy.types import Box, Detection

FORMAT = "convoy-mdpm"
VERSION = 1
HSV_RANGES = [0, 180, 0, 256, 0, 256]
"""OpenCV's 8-bit HSV: hue in [0, 180), saturation and value in [0, 256)."""


@dataclass(frozen=True)
class MDPMSettings:
    """Parameters of :class:`MDPMDetector` (defaults: the original's, with the paper's 1–3 Hz band)."""

    fps: float = setting(15.0, gt=0, le=240, doc="frame rate assumed when the timestamps do not give one")
    window: int = setting(15, ge=4, le=256, doc="frames in the temporal window T")
    work_width: int = setting(640, ge=32, le=4096, doc="frames are resized to this width")
    work_height: int = setting(480, ge=32, le=4096, doc="frames are resized to this height")
    cell_px: int = setting(30, ge=4, le=512, doc="square cell size at the working resolution")
    sequences: int = setting(10, ge=1, le=200, doc="motion directions kept by the HMM pruning (K)")
    top_cells: int = setting(20, ge=1, le=10000, doc="cells with high emission likelihood each frame")
    emission_eps: float = setting(0.2, gt=0, lt=0.5, doc="emission: 1 − ε for top cells, ε for the rest")
    transition_sigma: float = setting(2.0, gt=0, le=100, doc="std of the Gaussian transition, in cells")
    replace_prob: float = setting(0.5, ge=0, le=1, doc="probability a new state is replaced by a top cell")
    band_hz: tuple[float, ...] = setting((1.0, 3.0), length=2, ge=0, doc="frequency band of the gait, Hz")
    min_amplitude: float = setting(0.1, gt=0, le=1, doc="least mean band amplitude (map units) to accept")
    hann: bool = setting(False, doc="taper the window before the DFT")
    mask: str = setting(
        "gray",
        choices=("gray", "hsv", "learnt"),
        doc="per-pixel map: grayscale, an HSV colour mask, or the weights file's learnt colour model",
    )
    hsv_low: tuple[int, ...] = setting((20, 90, 150), length=3, ge=0, le=255, doc="HSV lower bound (yellow)")
    hsv_high: tuple[int, ...] = setting((50, 150, 220), length=3, ge=0, le=255, doc="HSV upper bound")
    cluster_px: float = setting(100.0, gt=0, doc="greedy clustering distance, working pixels")
    margin_px: float = setting(15.0, ge=0, doc="margin added around the cluster's cells, working pixels")
    seed: int = setting(0, ge=0, doc="seed of the state replacement")

    def __post_init__(self) -> None:
        lo, hi = self.band_hz
        if not lo < hi:
            raise ValueError(f"mdpm.band_hz must be (low, high) with low < high, got {self.band_hz}")


@dataclass(frozen=True)
class ColourModel:
    """P(robot | colour) on an HSV histogram grid: ``posterior`` has shape ``bins`` (h, s, v), values in [0, 1]."""

    posterior: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.posterior, dtype=np.float32)
        if p.ndim != 3 or min(p.shape) < 1 or p.shape[0] > 180 or max(p.shape[1:]) > 256:
            raise ValueError(f"colour model: posterior must be h×s×v bins (h ≤ 180, s, v ≤ 256), got shape {p.shape}")
        if not np.all(np.isfinite(p)) or p.min() < 0 or p.max() > 1:
            raise ValueError("colour model: posterior values must be finite and in [0, 1]")
        object.__setattr__(self, "posterior", p)
        # the bin of every 8-bit value in each channel, as cv2.calcHist counts it (uniform bins over
        # each range), pre-multiplied into a flat index; and the map's uint8 value of every bin
        bh, bs, bv = p.shape
        values = np.arange(256)
        h, s, v = (np.minimum(values * b // hi, b - 1) for b, hi in ((bh, HSV_RANGES[1]), (bs, 256), (bv, 256)))
        object.__setattr__(self, "_index", (h * bs * bv, s * bv, v))
        object.__setattr__(self, "_table", np.round(p.ravel() * 255.0).astype(np.uint8))

    @property
    def bins(self) -> tuple[int, int, int]:
        return tuple(int(b) for b in self.posterior.shape)  # type: ignore[return-value]

    def map(self, hsv: np.ndarray) -> np.ndarray:
        """Per-pixel P(robot | colour) of an 8-bit HSV image (H×W×3), as uint8 (0–255)."""
        h, s, v = self._index  # type: ignore[attr-defined]
        return self._table[h[hsv[..., 0]] + s[hsv[..., 1]] + v[hsv[..., 2]]]  # type: ignore[attr-defined]


def learnt_hsv(image: np.ndarray) -> np.ndarray:
    """The HSV pixels the learnt colour model sees: the BGR image at its own size after a 3×3 box blur."""
    import cv2

    return cv2.cvtColor(cv2.blur(image, (3, 3)), cv2.COLOR_BGR2HSV)


def save_mdpm(path: Path, colour: ColourModel, settings: dict[str, Any], meta: dict[str, Any] | None = None) -> None:
    """Write a learnt MDPM (its colour model and the settings it overrides) to ``path`` as JSON, atomically."""
    build(MDPMSettings, settings, source=str(path), prefix="settings")  # never write a file that cannot load
    blob = {
        "format": FORMAT,
        "version": VERSION,
        "model": "mdpm",
        "settings": settings,
        "colour": {"bins": list(colour.bins), "posterior": [round(float(v), 5) for v in colour.posterior.ravel()]},
        "meta": dict(meta or {}),
    }
    write_atomic(path, json.dumps(blob, indent=None, separators=(",", ":")) + "\n")


def load_mdpm(path: Path) -> tuple[MDPMSettings, ColourModel, dict[str, Any]]:
    """The settings, colour model and metadata of an MDPM weights file; ``WeightsError`` naming it if it is not one."""
    try:
        blob = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise WeightsError(f"{path}: detector.weights file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise WeightsError(f"{path}: not an MDPM weights file (JSON): {e}") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise WeightsError(f"{path}: not an MDPM weights file (format {FORMAT!r} expected)")
    if blob.get("version") != VERSION:
        raise WeightsError(f"{path}: MDPM weights version {blob.get('version')!r}, this convoy reads {VERSION}")
    try:
        settings = build(MDPMSettings, blob.get("settings", {}), source=str(path), prefix="settings")
        col = blob["colour"]
        bins = [int(b) for b in col["bins"]]
        colour = ColourModel(np.asarray(col["posterior"], dtype=np.float32).reshape(bins))
    except (ConfigError, KeyError, TypeError, ValueError) as e:
        raise WeightsError(f"{path}: bad MDPM weights: {e}") from None
    meta = blob.get("meta", {})
    return settings, colour, meta if isinstance(meta, dict) else {}


class MDPMDetector(Detector):
    """A stateful detector over a stream of frames: ``detect(image, t) -> list[Detection]``.

    ``colour`` is the learnt colour model that ``mask = "learnt"`` needs; ``weights_path`` names the
    file it came from, if any."""

    def __init__(
        self, settings: MDPMSettings | None = None, colour: ColourModel | None = None, weights_path: Path | None = None
    ) -> None:
        self.settings = settings if settings is not None else MDPMSettings()
        self.colour, self.weights_path = colour, weights_path
        s = self.settings
        if s.mask == "learnt" and colour is None:
            raise ValueError('mdpm.mask = "learnt" needs a colour model (an MDPM weights file)')
        self.nx = s.work_width // s.cell_px
        self.ny = s.work_height // s.cell_px
        if self.nx < 1 or self.ny < 1:
            raise ValueError(f"mdpm.cell_px ({s.cell_px}) must fit in the working size {s.work_width}×{s.work_height}")
        gy, gx = np.mgrid[0 : self.ny, 0 : self.nx]
        self._gx = gx.ravel().astype(float)
        self._gy = gy.ravel().astype(float)
        self.reset()

    def reset(self) -> None:
        """Forget the window and the motion directions."""
        self._obs: deque[np.ndarray] = deque(maxlen=self.settings.window)
        self._times: deque[float] = deque(maxlen=self.settings.window)
        self._paths: list[deque[int]] = []
        self._rng = np.random.default_rng(self.settings.seed)

    # -- stages ---------------------------------------------------------------------------------
    def observe(self, image: np.ndarray) -> np.ndarray:
        """Per-cell observation in [0, 1], flattened (cell id = y·nx + x)."""
        import cv2

        s = self.settings
        if image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"MDPM needs an H×W×3 BGR image, got shape {image.shape}")
        if s.mask == "learnt":
            # the colour model maps the camera's own pixels (a quarter of the work size's at 320×240;
            # the model was fitted on them, convoy.train.mdpm), and the map is resized
            m = self.colour.map(learnt_hsv(image))  # type: ignore[union-attr]
            m = cv2.resize(m, (s.work_width, s.work_height), interpolation=cv2.INTER_LINEAR)
        else:
            img = cv2.resize(image, (s.work_width, s.work_height), interpolation=cv2.INTER_AREA)
            img = cv2.blur(img, (3, 3))
            if s.mask == "hsv":
                hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
                m = cv2.inRange(hsv, np.array(s.hsv_low, np.uint8), np.array(s.hsv_high, np.uint8))
            else:
                m = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        m = m[: self.ny * s.cell_px, : self.nx * s.cell_px].astype(np.float32) / 255.0
        cells = m.reshape(self.ny, s.cell_px, self.nx, s.cell_px).mean(axis=(1, 3))
        return cells.ravel()

    def _evidence(self) -> np.ndarray:
        cur = self._obs[-1]
        if self.settings.mask in ("hsv", "learnt"):
            return cur
        return np.abs(cur - np.mean(np.stack(self._obs), axis=0))

    def _prune(self) -> None:
        """Advance every motion direction one frame (greedy HMM step), starting them if needed."""
        s = self.settings
        ev = self._evidence()
        order = np.argsort(-ev, kind="stable")
        top_k = order[: s.sequences]
        if not self._paths:
            self._paths = [deque([int(c)], maxlen=s.window) for c in top_k]
            return
        emission = np.full(ev.shape, s.emission_eps)
        emission[order[: s.top_cells]] = 1.0 - s.emission_eps
        log_em = np.log(emission)
        inv2s2 = 1.0 / (2.0 * s.transition_sigma**2)
        for i, path in enumerate(self._paths):
            prev = path[-1]
            d2 = (self._gx - self._gx[prev]) ** 2 + (self._gy - self._gy[prev]) ** 2
            nxt = int(np.argmax(log_em - d2 * inv2s2))
            if self._rng.random() < s.replace_prob:
                nxt = int(top_k[i % len(top_k)])
            path.append(nxt)

    def band_bins(self) -> tuple[np.ndarray, float]:
        """DFT bin indices inside ``band_hz`` for the current window, and the frame interval used."""
        s = self.settings
        n = len(self._times)
        dt = (self._times[-1] - self._times[0]) / (n - 1) if n > 1 else 0.0
        if not (dt > 0 and math.isfinite(dt)):
            dt = 1.0 / s.fps
        freqs = np.fft.rfftfreq(s.window, d=dt)
        lo, hi = s.band_hz
        eps = 1e-6 * (freqs[1] if len(freqs) > 1 else 1.0)
        bins = np.nonzero((freqs >= lo - eps) & (freqs <= hi + eps) & (freqs > 0))[0]
        return bins, dt

    def scores(self) -> np.ndarray:
        """Mean band amplitude of each motion direction's signal over the full window."""
        s = self.settings
        vol = np.stack(self._obs)  # T × cells
        bins, _ = self.band_bins()
        out = np.zeros(len(self._paths))
        if len(bins) == 0:
            return out
        win = np.hanning(s.window) if s.hann else np.ones(s.window)
        for i, path in enumerate(self._paths):
            cells = list(path)
            cells = [cells[0]] * (s.window - len(cells)) + cells  # a young path: pad with its start
            sig = vol[np.arange(s.window), cells]
            spec = np.abs(np.fft.rfft((sig - sig.mean()) * win))
            out[i] = float(np.mean(spec[bins]) * 2.0 / win.sum())
        return out

    def _box(self, cells: list[int]) -> Box:
        s = self.settings
        corners = [(self._gx[c] * s.cell_px, self._gy[c] * s.cell_px) for c in cells]
        clusters: list[tuple[list[tuple[float, float]], list[float]]] = []
        for x, y in corners:
            for members, centre in clusters:
                if math.hypot(x - centre[0], y - centre[1]) <= s.cluster_px:
                    members.append((x, y))
                    centre[0] += (x - centre[0]) / len(members)
                    centre[1] += (y - centre[1]) / len(members)
                    break
            else:
                clusters.append(([(x, y)], [x, y]))
        members = max(clusters, key=lambda c: len(c[0]))[0]
        xs, ys = [p[0] for p in members], [p[1] for p in members]
        x0, y0 = min(xs) - s.margin_px, min(ys) - s.margin_px
        x1, y1 = max(xs) + s.cell_px + s.margin_px, max(ys) + s.cell_px + s.margin_px
        w, h = float(s.work_width), float(s.work_height)
        return Box.from_xyxy(float(x0) / w, float(y0) / h, float(x1) / w, float(y1) / h).clipped()

    # -- interface --------------------------------------------------------------------------------
    def detect(self, image: np.ndarray, t: float) -> list[Detection]:
        """Add a frame taken at ``t``; the robot's box once the window holds a periodic signal."""
        if self._times and t <= self._times[-1]:
            raise ValueError(f"MDPM frames must come in time order: got t={t} after t={self._times[-1]}")
        self._obs.append(self.observe(image))
        self._times.append(float(t))
        self._prune()
        if len(self._obs) < self.settings.window:
            return []
        sc = self.scores()
        ok = np.nonzero(sc >= self.settings.min_amplitude)[0]
        if len(ok) == 0:
            return []
        box = self._box([self._paths[i][-1] for i in ok])
        mean = float(np.mean(sc[ok]))
        conf = mean / (mean + self.settings.min_amplitude)  # ½ at the threshold, → 1 above; never saturates
        return [Detection(box, conf)]


@DETECTORS.register("mdpm")
def from_settings(settings: DetectorSettings, config_dir: Path) -> MDPMDetector:
    """The ``mdpm`` detector of a robot TOML: the learnt MDPM of ``detector.weights`` (default: the
    shipped ``mdpm.json``); with no weights file anywhere, the original's defaults (grayscale map)."""
    if settings.weights:
        path = resolve_weights(settings, config_dir)
    else:
        path = next((p for p in default_weights_candidates("mdpm", config_dir) if p.is_file()), None)
        if path is None:
            return MDPMDetector(MDPMSettings())
    mdpm_settings, colour, _meta = load_mdpm(path)
    return MDPMDetector(mdpm_settings, colour, weights_path=path)
