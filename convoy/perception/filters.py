"""Motion models of a box on filterpy: the filter maths under the box tracker, apart from its policy.

A box is measured as ``z = (cx, cy, ln w, ln h)``. Each coordinate is modelled as a slowly
wandering *level* plus a *deviation* that reverts to it (an Ornstein–Uhlenbeck process):

* ``level``: a random walk (``*_level_std`` per √s), where the target is on average;
* ``deviation``: the target's swing about that level, stationary std ``*_dev_std``, relaxing back
  with time constant ``*_tau_s``;
* ``z = level + deviation + noise`` (``meas_*_std``).

Why this model and not constant velocity: on the real diver trajectories the motion of the box is
anti-persistent. The displacement of the last second predicts the next second's with a *negative*
slope (−0.15 to −0.3 for the centre and the log size; a one-off regression on train/): divers and
the robot's camera swing about a position, and the box jitters in size as limbs move. A
constant-velocity model extrapolates that swing and a constant-position model (holding the last box)
ignores that it reverts; this model predicts the deviation decaying back to the level, and gives
no velocity to extrapolate with (a target that stops or jitters stays put).

Centre noises are in box widths/heights, scaled by the current box (BoT-SORT); size noises are in
log units. The fitted defaults (``TrackerSettings``) leave the deviation small, so in practice the
filter is a lightly smoothing random walk: holding the last box is hard to beat on that data
(README, "Tracking and control"). ``F`` and ``Q`` are exact discretisations for the real time step of each predict.

:class:`BoxFilter` wraps one :class:`filterpy.kalman.KalmanFilter`; it knows nothing of detections,
gates or track lifetimes, which are the tracker's policy (:mod:`convoy.perception.tracker`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import IMMEstimator, KalmanFilter

MIN_SIZE = 1e-3
"""Boxes are never thinner than this (normalised), so log sizes stay finite."""

MAX_SIZE = 4.0
"""Nor larger than this (four image sizes): an output bound, never reached by sane input."""

_H = np.hstack([np.eye(4), np.eye(4)])


@dataclass(frozen=True)
class RevertingModel:
    """Noise parameters of the level-plus-reverting-deviation model (see the module docstring)."""

    pos_level_std: float
    pos_dev_std: float
    pos_tau_s: float
    size_level_std: float
    size_dev_std: float
    size_tau_s: float
    meas_pos_std: float
    meas_size_std: float

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"RevertingModel.{name} must be a finite number > 0, got {value!r}")

    def transition(self, dt: float, w: float, h: float) -> tuple[np.ndarray, np.ndarray]:
        """``(F, Q)`` over ``dt`` seconds for a box of size ``w × h`` (exact discretisation)."""
        a = np.array([math.exp(-dt / t) for t in (self.pos_tau_s, self.pos_tau_s, self.size_tau_s, self.size_tau_s)])
        F = np.diag(np.concatenate([np.ones(4), a]))
        level = np.array([self.pos_level_std * w, self.pos_level_std * h, self.size_level_std, self.size_level_std])
        dev = np.array([self.pos_dev_std * w, self.pos_dev_std * h, self.size_dev_std, self.size_dev_std])
        Q = np.diag(np.concatenate([level**2 * dt, dev**2 * (1.0 - a**2)]))
        return F, Q

    def measurement_noise(self, w: float, h: float) -> np.ndarray:
        """``R`` for a box of size ``w × h``."""
        return np.diag(
            [(self.meas_pos_std * w) ** 2, (self.meas_pos_std * h) ** 2, self.meas_size_std**2, self.meas_size_std**2]
        )

    def initial(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State and covariance from one measurement: the sum is known, its split into level and
        deviation is not (so the covariance of level and deviation is negative)."""
        w, h = _size(z)
        dev = np.array([self.pos_dev_std * w, self.pos_dev_std * h, self.size_dev_std, self.size_dev_std]) ** 2
        meas = np.diag(self.measurement_noise(w, h))
        P = np.block([[np.diag(4 * meas + dev), -np.diag(dev)], [-np.diag(dev), np.diag(dev)]])
        return np.concatenate([z, np.zeros(4)]), P

    def rate(self, x: np.ndarray) -> np.ndarray:
        """The rate of change of the expected measurement at state ``x`` (per second)."""
        return -x[4:] / np.array([self.pos_tau_s, self.pos_tau_s, self.size_tau_s, self.size_tau_s])


def _size(z: np.ndarray) -> tuple[float, float]:
    lo, hi = math.log(MIN_SIZE), math.log(MAX_SIZE)
    return math.exp(min(max(float(z[2]), lo), hi)), math.exp(min(max(float(z[3]), lo), hi))


def measurement(cx: float, cy: float, w: float, h: float) -> np.ndarray:
    """``z`` of a box: centre and log sizes (sizes floored at :data:`MIN_SIZE`)."""
    return np.array([cx, cy, math.log(max(w, MIN_SIZE)), math.log(max(h, MIN_SIZE))])


class BoxFilter:
    """One target's Kalman filter (:class:`filterpy.kalman.KalmanFilter`, 8 states, 4 measurements).

    ``predict`` takes the real time step and an optional image shift of the centre (the follower's
    own turn: it moves the level, the whole scene); ``update`` returns the normalised innovation
    squared (NIS) of the measurement it folds in.
    """

    def __init__(self, model: RevertingModel, z: np.ndarray) -> None:
        self.model = model
        self.kf = KalmanFilter(dim_x=8, dim_z=4)
        self.kf.H = _H.copy()
        x, P = model.initial(np.asarray(z, float))
        self.kf.x, self.kf.P = x, P
        self._estimate = self.kf  # what x and P read: the filter, or the IMM's mixture

    # -- state ---------------------------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        return self._estimate.x

    @property
    def P(self) -> np.ndarray:
        return self._estimate.P

    def state(self) -> tuple:
        """A copy of the filter's state, for :meth:`restore` (``(x, P)`` here)."""
        return self.kf.x.copy(), self.kf.P.copy()

    def restore(self, state: tuple) -> None:
        self.kf.x, self.kf.P = state[0].copy(), state[1].copy()

    def mean(self, x: np.ndarray | None = None) -> np.ndarray:
        """The expected measurement ``H x`` (of the current state unless ``x`` is given)."""
        return _H @ (self.kf.x if x is None else x)

    def size(self, x: np.ndarray | None = None) -> tuple[float, float]:
        """Box width and height of ``H x``, bounded to [:data:`MIN_SIZE`, :data:`MAX_SIZE`]."""
        return _size(self.mean(x))

    # -- maths ---------------------------------------------------------------------------------
    def predicted(self, dt: float, shift: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
        """``(x, P)`` predicted ``dt`` seconds on, without changing the filter."""
        if dt <= 0:
            x, P = self.state()
        else:
            F, Q = self.model.transition(dt, *self.size())
            x, P = F @ self.kf.x, F @ self.kf.P @ F.T + Q
        x[0] += shift[0]
        x[1] += shift[1]
        return x, P

    def predict(self, dt: float, shift: tuple[float, float] = (0.0, 0.0)) -> None:
        """Advance the filter ``dt`` seconds (``filterpy``'s predict with this step's ``F`` and ``Q``)."""
        if dt > 0:
            F, Q = self.model.transition(dt, *self.size())
            self.kf.predict(F=F, Q=Q)
        self.kf.x[0] += shift[0]
        self.kf.x[1] += shift[1]

    def innovation(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residual ``z − H x`` and its covariance ``S``."""
        S = _H @ self.kf.P @ _H.T + self.model.measurement_noise(*self.size())
        return np.asarray(z, float) - self.mean(), S

    def nis(self, z: np.ndarray) -> float:
        """Normalised innovation squared (the squared Mahalanobis distance) of ``z``."""
        y, S = self.innovation(z)
        return float(y @ np.linalg.solve(S, y))

    def update(self, z: np.ndarray) -> float:
        """Fold ``z`` in (Joseph form, in filterpy); returns its NIS before the update."""
        d2 = self.nis(z)
        self.kf.update(np.asarray(z, float), R=self.model.measurement_noise(*self.size()))
        self.kf.P = 0.5 * (self.kf.P + self.kf.P.T)
        return d2


class ImmBoxFilter(BoxFilter):
    """Two :class:`RevertingModel` filters mixed by :class:`filterpy.kalman.IMMEstimator`.

    A *quiet* model and a *jump* model whose levels wander ``jump_factor`` times faster: the box
    mostly keeps still and sometimes jumps (a limb swings into view, the camera lurches), which one
    Gaussian noise level cannot describe. The switching probabilities come from rates
    (``jump_rate_hz`` into a jump, ``settle_rate_hz`` out of it), so they follow the real time step.
    """

    def __init__(
        self, model: RevertingModel, z: np.ndarray, *, jump_factor: float, jump_rate_hz: float, settle_rate_hz: float
    ) -> None:
        if not (jump_factor >= 1 and jump_rate_hz > 0 and settle_rate_hz > 0):
            raise ValueError(
                f"need jump_factor ≥ 1 and positive rates, got {jump_factor}, {jump_rate_hz}, {settle_rate_hz}"
            )
        super().__init__(model, z)
        jump = RevertingModel(
            **{
                **vars(model),
                "pos_level_std": model.pos_level_std * jump_factor,
                "size_level_std": model.size_level_std * jump_factor,
            }
        )
        self.models = (model, jump)
        self.rates = (jump_rate_hz, settle_rate_hz)
        second = KalmanFilter(dim_x=8, dim_z=4)
        second.H = _H.copy()
        second.x, second.P = self.kf.x.copy(), self.kf.P.copy()
        self.filters = (self.kf, second)
        mu = np.array([settle_rate_hz, jump_rate_hz]) / (jump_rate_hz + settle_rate_hz)
        self.imm = IMMEstimator(list(self.filters), mu, self._switching(1.0 / 30))
        self._estimate = self.imm

    def _switching(self, dt: float) -> np.ndarray:
        p_in, p_out = (1.0 - math.exp(-r * dt) for r in self.rates)
        return np.array([[1.0 - p_in, p_in], [p_out, 1.0 - p_out]])

    def state(self) -> tuple:
        """A copy of the mixed ``(x, P)``, each model's ``(x, P)``, the model and mixing probabilities."""
        per_filter = tuple((f.x.copy(), f.P.copy()) for f in self.filters)
        return self.imm.x.copy(), self.imm.P.copy(), per_filter, self.imm.mu.copy(), self.imm.omega.copy()

    def restore(self, state: tuple) -> None:
        x, P, per_filter, mu, omega = state
        for f, (fx, fP) in zip(self.filters, per_filter, strict=True):
            f.x, f.P = fx.copy(), fP.copy()
        self.imm.x, self.imm.P, self.imm.mu, self.imm.omega = x.copy(), P.copy(), mu.copy(), omega.copy()

    def predicted(self, dt: float, shift: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
        # Both models share F (they differ in Q only), so the mixture predicts exactly as one filter with the mean Q.
        x, P = self.imm.x.copy(), self.imm.P.copy()
        if dt > 0:
            w, h = self.size()
            (F, Q0), (_, Q1) = (m.transition(dt, w, h) for m in self.models)
            mu = self.imm.mu
            x, P = F @ x, F @ P @ F.T + mu[0] * Q0 + mu[1] * Q1
        x[0] += shift[0]
        x[1] += shift[1]
        return x, P

    def predict(self, dt: float, shift: tuple[float, float] = (0.0, 0.0)) -> None:
        if dt > 0:
            w, h = self.size()
            for f, m in zip(self.filters, self.models, strict=True):
                f.F, f.Q = m.transition(dt, w, h)
            self.imm.M = self._switching(dt)
            self.imm._compute_mixing_probabilities()  # with this step's switching matrix
            self.imm.predict()
        for arr in (*(f.x for f in self.filters), self.imm.x):
            arr[0] += shift[0]
            arr[1] += shift[1]

    def update(self, z: np.ndarray) -> float:
        d2 = self.nis(z)
        R = self.model.measurement_noise(*self.size())
        for f in self.filters:
            f.R = R
        self.imm.update(np.asarray(z, float))
        for f in self.filters:
            f.P = 0.5 * (f.P + f.P.T)
        return d2
