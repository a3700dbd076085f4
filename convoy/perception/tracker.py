"""Single-target box trackers: the Kalman tracker of the agent and a hold-last-box baseline.

A tracker turns the detector's per-frame boxes into one :class:`~convoy.types.Track` the servo can
steer by. The interface is small (:class:`BoxTracker`: ``update``, ``predict``, ``reset``) and every
call takes the time, so the same tracker runs in lockstep simulation, over a recorded video and on
a robot. Trackers are chosen by name (``[tracker] name = "kalman"``) from :data:`TRACKERS`.

The Kalman tracker (:class:`KalmanBoxTracker`) is the tracking *policy* around a filter from
:mod:`convoy.perception.filters` (``filterpy.kalman.KalmanFilter``; the motion model and its noise
live there, so either can change alone). It follows ``notes/tracking.md``:

* the filter's state is the box (centre, log scale, log aspect), each a level with a damped
  velocity plus a short swing, the centre and scale pulled back to the servo's set point when one
  is given; stepped with the real time between calls, never a frame count (sizes stay positive,
  size noise is relative);
* process and measurement noise of the centre scale with the box (BoT-SORT: x with w, y with h);
* it keeps predicting through dropouts, reporting ``Track.stale_s`` (time since the last accepted
  detection) and ``Track.sigma`` (std of the centre, growing while it coasts), and drops the track
  ``drop_after_s`` after the last detection: no box is ever reported later than that;
* a detection with confidence ≥ ``high_confidence`` is accepted inside a wide Mahalanobis gate (or
  when it overlaps the last observation, OC-SORT's OCR); one in [``low_confidence``,
  ``high_confidence``) only inside the strict gate (ByteTrack's second pass); a confident detection
  outside the gate restarts the track once the track has gone ``reacquire_after_s`` without update,
  or at once when it repeats the one rejected the frame before (``confirm_reacquire``);
* the robot directly ahead is the nearest: a confident detection apart from the one continuing the
  track and ``nearer_ratio`` times its area or more takes the track over when it repeats the next
  frame (a track that slid onto the robot beyond the leader is handed back); the other way round,
  with ``farther_waits`` (on in the shipped robot files, off by default: a diver is one target), a
  confident detection outside the gate with at most 1/``nearer_ratio`` of the last observed box's
  area never restarts the track: the track coasts on the leader instead. A leader missed for a
  frame does not hand the follower to the robot beyond, whose box held at the desired size puts
  the follower where the leader is. The gate is not narrowed, so a box inside it (a part of the
  leader, or the robot beyond once the coasting gate has grown over it) still updates the track;
* "apart" above means not the same box by the paper's measure (IoU < 0.5): a box the detector draws
  across the robot beyond and the near half of the leader overlaps the leader's own box, yet is
  not it;
* on re-acquisition after a gap it replays a straight path of virtual observations through the gap
  (OC-SORT's observation-centric re-update), so the state is not left wrong by the coasting;
* the reported box has an edge on the image border where the estimate puts it within
  ``border_snap_sigmas`` standard deviations of it (a target cut by the image);
* the follower's own yaw and pitch rates, when given, move the predicted box by the image shift
  they cause (``Δcx = f_x·ω_yaw·dt``, ``Δcy = f_y·ω_pitch·dt`` with ``f`` the focal length in
  image widths/heights).

Sign convention of the own rates (the body's, as in :class:`~convoy.types.Command`): a positive yaw
rate turns the robot left (counter-clockwise seen from above), which moves the scene right in the
image; a positive pitch rate lifts the nose (``convoy.sim.geometry``), which moves the scene down.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

from convoy.perception.filters import (
    BoxFilter,
    Dynamics,
    H,
    ImmBoxFilter,
    MotionModel,
    measurement,
    preload,
    set_point_of,
)
from convoy.perception.registry import TRACKERS
from convoy.perception.settings import TrackerSettings
from convoy.types import Box, Detection, Track

__all__ = ["TRACKERS", "BoxTracker", "HoldLastTracker", "KalmanBoxTracker", "create_tracker", "focal_from_fov"]


class BoxTracker(ABC):
    """A single-target tracker fed with detections and explicit times (seconds, non-decreasing)."""

    @abstractmethod
    def update(
        self, detections: Sequence[Detection], t: float, own_rates: tuple[float, float] | None = None
    ) -> Track | None:
        """Advance to ``t``, fold in this frame's detections (maybe none); the track at ``t`` or None.

        ``own_rates`` are the (yaw, pitch) rates in rad/s the follower commanded since the last
        call (the command in force over the interval ending at ``t``), used to predict the image
        motion they caused; :meth:`predict` keeps using them. Raises ValueError if ``t`` is earlier
        than the last call.
        """

    @abstractmethod
    def predict(self, t: float, own_rates: tuple[float, float] | None = None) -> Track | None:
        """The track extrapolated to ``t`` without changing the tracker; None if there is none at ``t``.

        ``own_rates`` default to the ones given to the last :meth:`update`.
        """

    @abstractmethod
    def reset(self) -> None:
        """Forget the target (the next confident detection starts a new track)."""


def focal_from_fov(hfov_deg: float, aspect: float) -> tuple[float, float]:
    """Normalised focal lengths ``(f_x, f_y)``: pixels per radian over image width and height."""
    if not 0 < hfov_deg < 180 or aspect <= 0:
        raise ValueError(f"need 0 < hfov_deg < 180 and aspect > 0, got hfov_deg={hfov_deg}, aspect={aspect}")
    fx = 1.0 / (2.0 * math.tan(math.radians(hfov_deg) / 2.0))
    return fx, fx * aspect


def create_tracker(
    settings: TrackerSettings, *, focal: tuple[float, float], set_point: Box | None = None
) -> BoxTracker:
    """The tracker named by ``settings.name``.

    ``focal`` is the camera's normalised focal length ``(f_x, f_y)`` (see :func:`focal_from_fov`),
    which the tracker needs to fold the follower's own turn rates into its prediction.
    ``set_point`` is the box the follower's servo steers to (its centre and area count): the Kalman
    tracker's box returns towards it while it coasts, as the servo brings it back. None where
    nothing holds the target in place (a recording, a dataset).
    """
    return TRACKERS.create(settings.name, settings, focal=focal, set_point=set_point)


def _check_time(t: float, last: float | None) -> None:
    if not math.isfinite(t):
        raise ValueError(f"tracker time must be finite, got {t!r}")
    if last is not None and t < last:
        raise ValueError(f"tracker time went backwards: got t={t}, after t={last}")


def _rates(own_rates: tuple[float, float] | None) -> tuple[float, float]:
    if own_rates is None:
        return 0.0, 0.0
    yaw, pitch = float(own_rates[0]), float(own_rates[1])
    # A non-finite rate is a caller bug upstream; never let it into the state.
    return (yaw if math.isfinite(yaw) else 0.0, pitch if math.isfinite(pitch) else 0.0)


def _measurement(box: Box) -> np.ndarray:
    return measurement(box.cx, box.cy, box.w, box.h)


def _snapped(box: Box, Pz: np.ndarray, sigmas: float) -> Box:
    """``box`` with each edge that lies within ``sigmas`` standard deviations inside the image border
    moved onto it.

    A target cut by the image (a diver half out of view) has its visible edge exactly on the
    border, and stays cut while it moves; an estimated edge just inside is the border blurred by
    the noise. ``Pz`` is the covariance of ``(cx, cy, ln w, ln h)``; an edge's variance follows
    from it (``x0 = cx − w/2``: ``var cx + (w/2)² var ln w − w cov``).
    """
    if sigmas <= 0:
        return box
    x0, y0, x1, y1 = box.xyxy()
    edges = []
    for lo, hi, size, c, s in ((x0, x1, box.w, 0, 2), (y0, y1, box.h, 1, 3)):
        common = Pz[c, c] + 0.25 * size**2 * Pz[s, s]
        near = sigmas * math.sqrt(max(0.0, common - size * Pz[c, s]))
        far = sigmas * math.sqrt(max(0.0, common + size * Pz[c, s]))
        edges.append((0.0 if 0.0 < lo < near else lo, 1.0 if 1.0 - far < hi < 1.0 else hi))
    (x0, x1), (y0, y1) = edges
    return Box.from_xyxy(x0, y0, x1, y1)


def model_of(settings: TrackerSettings) -> MotionModel:
    """The motion model the settings describe (the noise values of ``[tracker]``)."""
    s = settings

    def group(g: str, revert: bool = True) -> Dynamics:
        return Dynamics(
            level_std=getattr(s, f"{g}_level_std"),
            vel_std=getattr(s, f"{g}_vel_std"),
            vel_tau_s=getattr(s, f"{g}_vel_tau_s"),
            dev_std=getattr(s, f"{g}_dev_std"),
            dev_tau_s=getattr(s, f"{g}_dev_tau_s"),
            revert_tau_s=getattr(s, f"{g}_revert_tau_s") if revert else math.inf,
        )

    return MotionModel(
        pos=group("pos"),
        scale=group("scale"),
        aspect=group("aspect", revert=False),
        meas_pos_std=s.meas_pos_std,
        meas_size_std=s.meas_size_std,
    )


@TRACKERS.register("kalman")
class KalmanBoxTracker(BoxTracker):
    """The agent's tracker (see the module docstring); the filter is :class:`~convoy.perception.filters.BoxFilter`.

    ``nis`` lists the normalised innovation squared of every accepted detection (a consistency
    check: with a well-tuned filter about 95 % lie below the 4-dof χ² 95 % bound, 9.4877);
    ``keep_nis = False`` stops collecting them.
    """

    def __init__(
        self,
        settings: TrackerSettings,
        *,
        focal: tuple[float, float],
        set_point: Box | None = None,
        keep_nis: bool = False,
    ) -> None:
        self.settings = settings
        self.focal = tuple(focal)
        if not all(math.isfinite(f) and f > 0 for f in self.focal):
            raise ValueError(f"tracker focal length must be two positive numbers, got {self.focal!r}")
        preload()
        self.model = model_of(settings)
        self.set_point = None if set_point is None else set_point_of(set_point.cx, set_point.cy, set_point.area)
        self.nis: list[float] | None = [] if keep_nis else None
        self._next_id = 1
        self._t: float | None = None
        self.reset()

    # -- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        self._filter: BoxFilter | None = None
        self._state_t = 0.0  # time the filter's state refers to
        self._last_det_t = 0.0
        self._last_z: np.ndarray | None = None
        self._last_conf = 0.0
        self._start_t = 0.0
        self._track_id = 0
        self._rates = (0.0, 0.0)
        self._posterior: tuple | None = None  # the filter's state at the last detection
        self._coasting = False
        self._candidate: Detection | None = None  # the confident detection the gate rejected last frame

    def _repeats(self, det: Detection) -> bool:
        """Whether ``det`` repeats (IoU ≥ 0.3) the detection set aside last frame."""
        c = self._candidate
        return c is not None and det.box.iou(c.box) >= 0.3

    def _confirmed(self, det: Detection) -> bool:
        """Whether a gated-out confident detection repeats last frame's (the target really moved)."""
        return self.settings.confirm_reacquire and self._repeats(det)

    @property
    def _x(self) -> np.ndarray | None:
        return None if self._filter is None else self._filter.x

    @property
    def _P(self) -> np.ndarray | None:
        return None if self._filter is None else self._filter.P

    def _shift(self, dt: float, rates: tuple[float, float]) -> tuple[float, float]:
        """Image shift of the centre caused by the follower's own turn over ``dt``."""
        if not self.settings.ego_motion or dt <= 0:
            return 0.0, 0.0
        return self.focal[0] * rates[0] * dt, self.focal[1] * rates[1] * dt

    def _start(self, det: Detection, t: float) -> None:
        z = _measurement(det.box)
        s = self.settings
        self._filter = (
            BoxFilter(self.model, z, self.set_point)
            if s.motion == "single"
            else ImmBoxFilter(
                self.model,
                z,
                self.set_point,
                jump_factor=s.jump_factor,
                jump_rate_hz=s.jump_rate_hz,
                settle_rate_hz=s.settle_rate_hz,
            )
        )
        self._observed(det, z, t)
        self._start_t = t
        self._track_id = self._next_id
        self._next_id += 1

    def _accept(self, det: Detection, t: float) -> None:
        """Fold an accepted detection in; replays the gap first if the track was coasting (ORU)."""
        s = self.settings
        f = self._filter
        assert f is not None
        z = _measurement(det.box)
        if s.oru and self._coasting and self._last_z is not None and self._posterior is not None:
            # Back to the state at the last observation, then a straight path of virtual
            # observations through the gap; own rates are left out (the path already holds them).
            f.restore(self._posterior)
            t0 = self._last_det_t
            gap = t - t0
            n = int(gap / s.oru_step_s)
            for k in range(1, n):
                tk = t0 + k * s.oru_step_s
                if tk >= t - 1e-9:
                    break
                f.predict(s.oru_step_s)
                frac = (tk - self._last_det_t) / gap
                f.update(self._last_z + frac * (z - self._last_z))
                t0 = tk
            f.predict(t - t0)
        d2 = f.update(z)
        if self.nis is not None:
            self.nis.append(d2)
        self._observed(det, z, t)

    def _observed(self, det: Detection, z: np.ndarray, t: float) -> None:
        """Make ``det`` (measured as ``z``, already in the filter) the track's last observation, at ``t``."""
        assert self._filter is not None
        self._state_t = t
        self._last_det_t = t
        self._last_z = z
        self._last_conf = det.confidence
        self._posterior = self._filter.state()
        self._coasting = False
        self._candidate = None

    def _select(self, detections: Sequence[Detection]) -> Detection | None:
        """The detection that continues the track, or None (gating, two confidence passes)."""
        s = self.settings
        f = self._filter
        assert f is not None
        last_box = self._box_of(self._last_z) if self._last_z is not None else None
        best_high: tuple[float, Detection] | None = None
        best_low: tuple[float, Detection] | None = None
        for det in detections:
            if det.confidence < s.low_confidence:
                continue
            d2 = f.nis(_measurement(det.box))
            if det.confidence >= s.high_confidence:
                ok = d2 <= s.wide_gate_chi2 or (last_box is not None and det.box.iou(last_box) >= 0.3)
                if ok and (best_high is None or d2 < best_high[0]):
                    best_high = (d2, det)
            elif d2 <= s.gate_chi2 and (best_low is None or d2 < best_low[0]):
                best_low = (d2, det)
        best = best_high or best_low
        return best[1] if best is not None else None

    def _nearer(self, detections: Sequence[Detection], det: Detection) -> Detection | None:
        """The largest confident detection apart from ``det`` (IoU < 0.5) with at least
        ``nearer_ratio`` times its area, or None: in a line of robots the one directly ahead is the
        nearest, so a track that slid onto the robot beyond it is handed back."""
        s = self.settings
        if s.nearer_ratio <= 0:
            return None
        least = s.nearer_ratio * det.box.w * det.box.h
        found = [
            d
            for d in detections
            if d.confidence >= s.init_confidence and d.box.w * d.box.h >= least and d.box.iou(det.box) < 0.5
        ]
        return max(found, key=lambda d: d.box.w * d.box.h, default=None)

    def _farther_area(self) -> float:
        """With ``farther_waits``, a box of at most this area is a robot farther off than the last
        observed one (1/``nearer_ratio`` of its area); -1 where the rule is off."""
        s = self.settings
        if not s.farther_waits or s.nearer_ratio <= 0 or self._last_z is None:
            return -1.0
        return self._box_of(self._last_z).area / s.nearer_ratio

    @staticmethod
    def _box_of(z: np.ndarray) -> Box:
        return Box(float(z[0]), float(z[1]), math.exp(float(z[2])), math.exp(float(z[3])))

    def _track(self, x: np.ndarray, P: np.ndarray, t: float) -> Track:
        s = self.settings
        f = self._filter
        assert f is not None
        cx, cy = (float(v) for v in f.mean(x)[:2])
        w, h = f.size(x)
        Pz = H @ P @ H.T  # covariance of (cx, cy, ln w, ln h)
        box = _snapped(Box(cx, cy, w, h), Pz, s.border_snap_sigmas)
        rate = f.rate(x)  # of (cx, cy, s, a)
        stale = max(0.0, t - self._last_det_t)
        return Track(
            box=box,
            velocity=(float(rate[0]), float(rate[1]), float(rate[2] + rate[3]) * w, float(rate[2] - rate[3]) * h),
            stale_s=stale,
            sigma=math.sqrt(max(0.0, 0.5 * (Pz[0, 0] + Pz[1, 1]))),
            track_id=self._track_id,
            confidence=self._last_conf * max(0.0, 1.0 - stale / s.drop_after_s),
            age_s=max(0.0, t - self._start_t),
        )

    # -- interface -------------------------------------------------------------------------------
    def update(
        self, detections: Sequence[Detection], t: float, own_rates: tuple[float, float] | None = None
    ) -> Track | None:
        _check_time(t, self._t)
        self._t = t
        s = self.settings
        rates = _rates(own_rates)
        if self._filter is not None and t - self._last_det_t > s.drop_after_s:
            self.reset()
        if self._filter is not None:
            dt = t - self._state_t
            self._filter.predict(dt, self._shift(dt, rates))
            self._state_t = t
            det = self._select(detections)
            nearer = self._nearer(detections, det) if det is not None else None
            if nearer is not None and self._repeats(nearer):
                self._start(nearer, t)
            elif det is not None:
                self._accept(det, t)
                self._candidate = nearer
            else:
                farther = self._farther_area()
                confident = [d for d in detections if d.confidence >= s.init_confidence and d.box.area > farther]
                best = max(confident, key=lambda d: d.confidence) if confident else None
                if best is not None and (t - self._last_det_t >= s.reacquire_after_s or self._confirmed(best)):
                    self._start(best, t)
                else:
                    self._coasting = True
                    self._candidate = best
        else:
            confident = [d for d in detections if d.confidence >= s.init_confidence]
            if confident:
                self._start(max(confident, key=lambda d: d.confidence), t)
        self._rates = rates
        if self._filter is None:
            return None
        return self._track(self._filter.x, self._filter.P, t)

    def predict(self, t: float, own_rates: tuple[float, float] | None = None) -> Track | None:
        _check_time(t, None)
        if self._filter is None or t - self._last_det_t > self.settings.drop_after_s:
            return None
        rates = _rates(own_rates) if own_rates is not None else self._rates
        dt = max(0.0, t - self._state_t)
        x, P = self._filter.predicted(dt, self._shift(dt, rates))
        return self._track(x, P, t)


@TRACKERS.register("hold")
class HoldLastTracker(BoxTracker):
    """Baseline: report the last confident detection unchanged until ``drop_after_s`` without one."""

    def __init__(
        self,
        settings: TrackerSettings | None = None,
        *,
        focal: tuple[float, float] | None = None,
        set_point: Box | None = None,
    ) -> None:
        self.settings = settings if settings is not None else TrackerSettings()
        self._next_id = 1
        self._t: float | None = None
        self.reset()

    def reset(self) -> None:
        self._det: Detection | None = None
        self._det_t = 0.0
        self._start_t = 0.0
        self._track_id = 0

    def update(
        self, detections: Sequence[Detection], t: float, own_rates: tuple[float, float] | None = None
    ) -> Track | None:
        _check_time(t, self._t)
        self._t = t
        confident = [d for d in detections if d.confidence >= self.settings.init_confidence]
        if confident:
            if self._det is None or t - self._det_t > self.settings.drop_after_s:
                self._track_id = self._next_id
                self._next_id += 1
                self._start_t = t
            self._det = max(confident, key=lambda d: d.confidence)
            self._det_t = t
        return self.predict(t)

    def predict(self, t: float, own_rates: tuple[float, float] | None = None) -> Track | None:
        if self._det is None or t - self._det_t > self.settings.drop_after_s:
            return None
        stale = max(0.0, t - self._det_t)
        return Track(
            box=self._det.box,
            velocity=(0.0, 0.0, 0.0, 0.0),
            stale_s=stale,
            sigma=0.0,
            track_id=self._track_id,
            confidence=self._det.confidence * max(0.0, 1.0 - stale / self.settings.drop_after_s),
            age_s=max(0.0, t - self._start_t),
        )
