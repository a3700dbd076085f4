"""Single-target box trackers: the Kalman tracker of the agent and a hold-last-box baseline.

A tracker turns the detector's per-frame boxes into one :class:`~convoy.types.Track` the servo can
steer by. The interface is small (:class:`BoxTracker`: ``update``, ``predict``, ``reset``) and every
call takes the time, so the same tracker runs in lockstep simulation, over a recorded video and on
a robot. Trackers are chosen by name (``[tracker] name = "kalman"``) from :data:`TRACKERS`.

The Kalman tracker (:class:`KalmanBoxTracker`) follows the recommendations of
``notes/tracking.md``:

* state ``(cx, cy, ln w, ln h)`` and their rates, so sizes stay positive and size noise is relative;
  a damped constant-velocity model (velocities relax to zero with ``velocity_tau_s``) stepped with
  the real time between calls, never a frame count;
* process and measurement noise of the centre scale with the box (BoT-SORT: x with w, y with h);
* it keeps predicting through dropouts, reporting ``Track.stale_s`` (time since the last accepted
  detection) and ``Track.sigma`` (std of the centre, growing while it coasts), and drops the track
  ``drop_after_s`` after the last detection: no box is ever reported later than that;
* a detection with confidence ≥ ``high_confidence`` is accepted inside a wide Mahalanobis gate (or
  when it overlaps the last observation, OC-SORT's OCR); one in [``low_confidence``,
  ``high_confidence``) only inside the strict gate (ByteTrack's second pass); a confident detection
  outside the gate restarts the track once the track has gone ``reacquire_after_s`` without update;
* on re-acquisition after a gap it replays a straight path of virtual observations through the gap
  (OC-SORT's observation-centric re-update), so the velocity is not left wrong by the coasting;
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

from convoy.perception.registry import TRACKERS
from convoy.perception.settings import TrackerSettings
from convoy.types import Box, Detection, Track

MIN_SIZE = 1e-3
"""Boxes are never thinner than this (normalised), so log sizes stay finite."""

_MAX_LOG_SIZE = math.log(4.0)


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


def create_tracker(settings: TrackerSettings, *, focal: tuple[float, float]) -> BoxTracker:
    """The tracker named by ``settings.name``.

    ``focal`` is the camera's normalised focal length ``(f_x, f_y)`` (see :func:`focal_from_fov`),
    which the tracker needs to fold the follower's own turn rates into its prediction.
    """
    return TRACKERS.create(settings.name, settings, focal=focal)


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
    return np.array([box.cx, box.cy, math.log(max(box.w, MIN_SIZE)), math.log(max(box.h, MIN_SIZE))])


@TRACKERS.register("kalman")
class KalmanBoxTracker(BoxTracker):
    """The agent's tracker (see the module docstring). Costs about 30–60 µs per update."""

    def __init__(self, settings: TrackerSettings, *, focal: tuple[float, float]) -> None:
        self.settings = settings
        self.focal = tuple(focal)
        if not all(math.isfinite(f) and f > 0 for f in self.focal):
            raise ValueError(f"tracker focal length must be two positive numbers, got {self.focal!r}")
        self._H = np.hstack([np.eye(4), np.zeros((4, 4))])
        self._next_id = 1
        self._t: float | None = None
        self.reset()

    # -- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        self._x: np.ndarray | None = None
        self._P: np.ndarray | None = None
        self._state_t = 0.0  # time the state refers to
        self._last_det_t = 0.0
        self._last_z: np.ndarray | None = None
        self._last_conf = 0.0
        self._start_t = 0.0
        self._track_id = 0
        self._rates = (0.0, 0.0)
        self._frozen: tuple[np.ndarray, np.ndarray, float] | None = None  # (x, P, t) at the first miss
        self._posterior: tuple[np.ndarray, np.ndarray] = (np.zeros(8), np.eye(8))

    # -- model -----------------------------------------------------------------------------------
    def _transition(self, x: np.ndarray, P: np.ndarray, dt: float, rates: tuple[float, float]):
        """Predict ``(x, P)`` forward by ``dt`` under the damped constant-velocity model."""
        s = self.settings
        if dt <= 0:
            return x.copy(), P.copy()
        tau = s.velocity_tau_s
        a = math.exp(-dt / tau)
        gain = tau * (1.0 - a)
        F = np.eye(8)
        for i in range(4):
            F[i, i + 4] = gain
            F[i + 4, i + 4] = a
        xn = F @ x
        if s.ego_motion:
            xn[0] += self.focal[0] * rates[0] * dt
            xn[1] += self.focal[1] * rates[1] * dt
        w, h = math.exp(x[2]), math.exp(x[3])
        q = np.array([(s.accel_std * w) ** 2, (s.accel_std * h) ** 2, s.size_rate_std**2, s.size_rate_std**2])
        Q = np.zeros((8, 8))
        d3, d2 = dt**3 / 3.0, dt**2 / 2.0
        for i in range(4):
            Q[i, i] = q[i] * d3
            Q[i, i + 4] = Q[i + 4, i] = q[i] * d2
            Q[i + 4, i + 4] = q[i] * dt
        Pn = F @ P @ F.T + Q
        xn[2:4] = np.clip(xn[2:4], math.log(MIN_SIZE), _MAX_LOG_SIZE)
        return xn, Pn

    def _R(self, x: np.ndarray) -> np.ndarray:
        s = self.settings
        w, h = math.exp(x[2]), math.exp(x[3])
        return np.diag([(s.meas_pos_std * w) ** 2, (s.meas_pos_std * h) ** 2, s.meas_size_std**2, s.meas_size_std**2])

    def _innovation(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        S = self._H @ P @ self._H.T + self._R(x)
        return z - self._H @ x, S

    def _mahalanobis2(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> float:
        y, S = self._innovation(x, P, z)
        return float(y @ np.linalg.solve(S, y))

    def _correct(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y, S = self._innovation(x, P, z)
        K = np.linalg.solve(S, self._H @ P).T  # P H' S^-1 (S symmetric)
        xn = x + K @ y
        IKH = np.eye(8) - K @ self._H
        Pn = IKH @ P @ IKH.T + K @ self._R(x) @ K.T  # Joseph form: stays symmetric positive definite
        xn[2:4] = np.clip(xn[2:4], math.log(MIN_SIZE), _MAX_LOG_SIZE)
        return xn, 0.5 * (Pn + Pn.T)

    def _start(self, det: Detection, t: float) -> None:
        s = self.settings
        z = _measurement(det.box)
        self._x = np.concatenate([z, np.zeros(4)])
        w, h = math.exp(z[2]), math.exp(z[3])
        pos = [
            (2 * s.meas_pos_std * w) ** 2,
            (2 * s.meas_pos_std * h) ** 2,
            (2 * s.meas_size_std) ** 2,
            (2 * s.meas_size_std) ** 2,
        ]
        vel = [
            (s.init_velocity_std * w) ** 2,
            (s.init_velocity_std * h) ** 2,
            s.init_velocity_std**2,
            s.init_velocity_std**2,
        ]
        self._P = np.diag(pos + vel)
        self._state_t = t
        self._last_det_t = t
        self._start_t = t
        self._last_z = z
        self._last_conf = det.confidence
        self._frozen = None
        self._posterior = (self._x.copy(), self._P.copy())
        self._track_id = self._next_id
        self._next_id += 1

    def _accept(self, det: Detection, t: float) -> None:
        """Fold an accepted detection in; replays the gap first if the track was coasting (ORU)."""
        s = self.settings
        z = _measurement(det.box)
        if s.oru and self._frozen is not None and self._last_z is not None:
            x, P, t0 = self._frozen
            gap = t - t0
            n = int(gap / s.oru_step_s)
            for k in range(1, n):
                tk = t0 + k * s.oru_step_s
                if tk >= t - 1e-9:
                    break
                x, P = self._transition(x, P, s.oru_step_s, (0.0, 0.0))
                frac = (tk - t0) / gap
                x, P = self._correct(x, P, self._last_z + frac * (z - self._last_z))
                t0 = tk
            x, P = self._transition(x, P, t - t0, (0.0, 0.0))
            self._x, self._P = x, P
        assert self._x is not None and self._P is not None
        self._x, self._P = self._correct(self._x, self._P, z)
        self._state_t = t
        self._last_det_t = t
        self._last_z = z
        self._last_conf = det.confidence
        self._frozen = None
        self._posterior = (self._x.copy(), self._P.copy())

    def _select(self, detections: Sequence[Detection]) -> Detection | None:
        """The detection that continues the track, or None (gating, two confidence passes)."""
        s = self.settings
        assert self._x is not None and self._P is not None
        last_box = self._box_of(self._last_z) if self._last_z is not None else None
        best_high: tuple[float, Detection] | None = None
        best_low: tuple[float, Detection] | None = None
        for det in detections:
            if det.confidence < s.low_confidence:
                continue
            d2 = self._mahalanobis2(self._x, self._P, _measurement(det.box))
            if det.confidence >= s.high_confidence:
                ok = d2 <= s.wide_gate_chi2 or (last_box is not None and det.box.iou(last_box) >= 0.3)
                if ok and (best_high is None or d2 < best_high[0]):
                    best_high = (d2, det)
            elif d2 <= s.gate_chi2 and (best_low is None or d2 < best_low[0]):
                best_low = (d2, det)
        if best_high is not None:
            return best_high[1]
        return best_low[1] if best_low is not None else None

    @staticmethod
    def _box_of(z: np.ndarray) -> Box:
        return Box(float(z[0]), float(z[1]), math.exp(float(z[2])), math.exp(float(z[3])))

    def _track(self, x: np.ndarray, P: np.ndarray, t: float) -> Track:
        s = self.settings
        w, h = math.exp(float(x[2])), math.exp(float(x[3]))
        stale = max(0.0, t - self._last_det_t)
        return Track(
            box=Box(float(x[0]), float(x[1]), w, h),
            velocity=(float(x[4]), float(x[5]), float(x[6]) * w, float(x[7]) * h),
            stale_s=stale,
            sigma=math.sqrt(max(0.0, 0.5 * (P[0, 0] + P[1, 1]))),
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
        if self._x is not None and t - self._last_det_t > s.drop_after_s:
            self.reset()
        if self._x is not None:
            assert self._P is not None
            self._x, self._P = self._transition(self._x, self._P, t - self._state_t, rates)
            self._state_t = t
            det = self._select(detections)
            if det is not None:
                self._accept(det, t)
            else:
                confident = [d for d in detections if d.confidence >= s.init_confidence]
                if confident and t - self._last_det_t >= s.reacquire_after_s:
                    self._start(max(confident, key=lambda d: d.confidence), t)
                elif self._frozen is None and self._last_z is not None:
                    # First miss: remember the state at the last observation for the ORU replay.
                    self._frozen = self._frozen_state()
        else:
            confident = [d for d in detections if d.confidence >= s.init_confidence]
            if confident:
                self._start(max(confident, key=lambda d: d.confidence), t)
        self._rates = rates
        if self._x is None:
            return None
        assert self._P is not None
        return self._track(self._x, self._P, t)

    def _frozen_state(self) -> tuple[np.ndarray, np.ndarray, float]:
        # The state was corrected at _last_det_t and only predicted since: replay from the posterior.
        x, P = self._posterior
        return x.copy(), P.copy(), self._last_det_t

    def predict(self, t: float, own_rates: tuple[float, float] | None = None) -> Track | None:
        if not math.isfinite(t):
            raise ValueError(f"tracker time must be finite, got {t!r}")
        if self._x is None or t - self._last_det_t > self.settings.drop_after_s:
            return None
        assert self._P is not None
        rates = _rates(own_rates) if own_rates is not None else self._rates
        x, P = self._transition(self._x, self._P, max(0.0, t - self._state_t), rates)
        return self._track(x, P, t)


@TRACKERS.register("hold")
class HoldLastTracker(BoxTracker):
    """Baseline: report the last confident detection unchanged until ``drop_after_s`` without one."""

    def __init__(self, settings: TrackerSettings | None = None, *, focal: tuple[float, float] | None = None) -> None:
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
