"""Motion models of a box on filterpy: the filter maths under the box tracker, apart from its policy.

**Coordinates.** A box ``(cx, cy, w, h)`` is filtered as ``c = (cx, cy, s, a)``: the centre, the
log *scale* ``s = ½(ln w + ln h)`` (half the log area: what range changes) and the log *aspect*
``a = ½(ln w − ln h)`` (what the target's turning changes). It is measured as
``z = (cx, cy, ln w, ln h)``, a linear function of ``c``.

**Motion.** Each coordinate is the sum of a *level* ``L`` and a *deviation* ``D``; the level has a
*velocity* ``V``. In continuous time, with ``W`` independent unit Wiener processes,

* ``dL = (V − (L − L*)/τ_revert) dt + σ_level dW``: the level wanders, pushed by its velocity and,
  when a set point ``L*`` is given, pulled back to it (an Ornstein–Uhlenbeck level). The set
  point is where the follower's servo keeps the box (its desired centre and area), so a box knocked
  off it drifts back as the servo corrects; there is none for the aspect, which no servo holds;
* ``dV = −V/τ_vel dt + σ_vel √(2/τ_vel) dW``: a damped velocity (stationary std ``σ_vel``), so a
  motion persists for about ``τ_vel`` and is not extrapolated for ever (a target that stops is not
  predicted to keep going);
* ``dD = −D/τ_dev dt + σ_dev √(2/τ_dev) dW``: a short swing about the level (limbs, flippers, the
  camera's jitter) that dies out instead of being followed.

Centre noises are in box widths/heights, scaled by the current box (BoT-SORT); scale and aspect
noises are in log units. ``F`` and ``Q`` are exact discretisations (Van Loan) for the real time
step of each predict. Why this model: on the real diver trajectories (``convoy bench tracker``) a
box's motion persists for a fraction of a second, its size returns towards its usual value within
seconds, and jumps between long quiet stretches are common; the parameters are maximum-likelihood
fits of the innovations on the train split (``convoy bench tracker --fit``).

:class:`BoxFilter` wraps one :class:`filterpy.kalman.KalmanFilter` (12 states, 4 measurements);
:class:`ImmBoxFilter` mixes a quiet and a jumpy version of the model with
:class:`filterpy.kalman.IMMEstimator`. Neither knows of detections, gates or track lifetimes,
which are the tracker's policy (:mod:`convoy.perception.tracker`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields, replace

import numpy as np

# filterpy and scipy are imported by :func:`preload`, which a tracker calls when it is built:
# filterpy's package imports scipy.stats, about a second on this project's machines, which an agent
# without perception, and every command passing through this module, would otherwise wait for
# before it joins the fleet. (Left to the first filter, the import would stall the first detection.)


def preload() -> None:
    """Import filterpy and scipy now, where a tracker is built (the agent does so in the background)."""
    import filterpy.kalman  # noqa: F401
    import scipy.linalg  # noqa: F401


MIN_SIZE = 1e-3
"""Boxes are never thinner than this (normalised), so log sizes stay finite."""

MAX_SIZE = 4.0
"""Nor larger than this (four image sizes): an output bound, never reached by sane input."""

GROUPS = ("pos", "scale", "aspect")
"""The parameter groups: the centre (both axes), the log scale and the log aspect."""

_GROUP_OF = (0, 0, 1, 2)  # the group of each coordinate (cx, cy, s, a)
_M = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 1.0], [0, 0, 1.0, -1.0]])  # z = M c
_M_INV = np.linalg.inv(_M)
H = np.hstack([_M, _M, np.zeros((4, 4))])
"""Measurement matrix: the state is ``[L (4), D (4), V (4)]`` and ``z = M (L + D)``."""
_IDX = [np.array([i, 4 + i, 8 + i]) for i in range(4)]  # (L, D, V) of coordinate i in the state
_BLOCK = [np.ix_(i, i) for i in _IDX]  # coordinate i's 3×3 block of F and Q


@dataclass(frozen=True)
class Dynamics:
    """One coordinate's motion (see the module docstring); ``revert_tau_s = math.inf`` never reverts."""

    level_std: float
    vel_std: float
    vel_tau_s: float
    dev_std: float
    dev_tau_s: float
    revert_tau_s: float = math.inf

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            ok = isinstance(v, (int, float)) and v > 0 and (math.isfinite(v) or f.name == "revert_tau_s")
            if not ok:
                raise ValueError(f"Dynamics.{f.name} must be a number > 0, got {v!r}")

    def drift(self, reverting: bool) -> np.ndarray:
        """The continuous-time matrix ``A`` of ``(L, D, V)``: ``d(L, D, V)/dt = A (L, D, V) + noise``."""
        a = np.zeros((3, 3))
        a[0, 0] = -1.0 / self.revert_tau_s if reverting else 0.0
        a[0, 2] = 1.0
        a[1, 1] = -1.0 / self.dev_tau_s
        a[2, 2] = -1.0 / self.vel_tau_s
        return a

    def densities(self) -> tuple[float, float, float]:
        """Spectral densities of the independent noises driving ``L``, ``D`` and ``V``."""
        return self.level_std**2, 2.0 * self.dev_std**2 / self.dev_tau_s, 2.0 * self.vel_std**2 / self.vel_tau_s

    def diffusion(self) -> np.ndarray:
        """Spectral density of the noise driving ``(L, D, V)`` (the diagonal of :meth:`densities`)."""
        return np.diag(self.densities())

    def stationary(self) -> tuple[float, float]:
        """Variances of ``D`` and ``V`` in their steady state (the initial uncertainty of a new track)."""
        return self.dev_std**2, self.vel_std**2


@functools.lru_cache(maxsize=1024)
def discretise(dyn: Dynamics, reverting: bool, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(F, Q)`` of one coordinate over ``dt`` (unit scale): the exact discretisation, in closed form.

    The deviation is independent of the level and velocity, so ``F`` and ``Q`` are sums of
    exponentials (the integrals of Van Loan's method, done by hand). Camera stamps jitter, so nearly
    every step is a new ``dt``; the closed form costs about 11 µs where ``expm`` of the 6×6 Van Loan
    matrix cost 0.11 ms per coordinate (timeit, this project's 2-core machine). Where the level's pull and the
    velocity's decay are within 1 % of each other the closed form divides by their small difference,
    and :func:`van_loan` is used. (At small ``dt`` the level's own noise dominates ``Q``, so the
    cancellation in the velocity's terms stays far below it: ``tests/perception/test_filters.py``
    checks both against each other from 0.1 ms to 5 s.)
    """
    a = 1.0 / dyn.revert_tau_s if reverting else 0.0  # the level's pull back
    b = 1.0 / dyn.vel_tau_s
    d = 1.0 / dyn.dev_tau_s
    if abs(a - b) < 0.01 * b:
        return van_loan(dyn, reverting, dt)
    s_level, s_dev, s_vel = dyn.densities()

    def e(c: float) -> float:  # ∫₀ᵈᵗ e^(−c s) ds
        return dt if c == 0.0 else -math.expm1(-c * dt) / c

    g = (math.expm1(-b * dt) - math.expm1(-a * dt)) / (a - b)  # the velocity's push on the level
    e_aa, e_ab, e_bb = e(2 * a), e(a + b), e(2 * b)
    q_lv = s_vel * (e_bb - e_ab) / (a - b)
    f = np.array([[math.exp(-a * dt), 0.0, g], [0.0, math.exp(-d * dt), 0.0], [0.0, 0.0, math.exp(-b * dt)]])
    q = np.array(
        [
            [s_level * e_aa + s_vel * (e_bb - 2 * e_ab + e_aa) / (a - b) ** 2, 0.0, q_lv],
            [0.0, s_dev * e(2 * d), 0.0],
            [q_lv, 0.0, s_vel * e_bb],
        ]
    )
    return f, q


def van_loan(dyn: Dynamics, reverting: bool, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(F, Q)`` of one coordinate over ``dt`` by Van Loan's matrix exponential (the reference)."""
    a = dyn.drift(reverting)
    m = np.zeros((6, 6))
    m[:3, :3] = -a
    m[:3, 3:] = dyn.diffusion()
    m[3:, 3:] = a.T
    from scipy.linalg import expm

    e = expm(m * dt)
    f = e[3:, 3:].T
    q = f @ e[:3, 3:]
    return f, 0.5 * (q + q.T)


@dataclass(frozen=True)
class MotionModel:
    """The dynamics of the three groups and the measurement noise (the values of ``[tracker]``).

    ``meas_pos_std`` is the detector's centre noise in box widths/heights, ``meas_size_std`` its
    noise of ``ln w`` and ``ln h`` (each, independent).
    """

    pos: Dynamics
    scale: Dynamics
    aspect: Dynamics
    meas_pos_std: float
    meas_size_std: float

    def __post_init__(self) -> None:
        for name in ("meas_pos_std", "meas_size_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"MotionModel.{name} must be a finite number > 0, got {v!r}")
        if math.isfinite(self.aspect.revert_tau_s):
            raise ValueError("MotionModel.aspect cannot revert: no set point holds the aspect")

    def with_level_factor(self, factor: float) -> MotionModel:
        """The same model with every level wandering ``factor`` times faster (the IMM's jump model)."""
        return replace(
            self, **{g: replace(getattr(self, g), level_std=getattr(self, g).level_std * factor) for g in GROUPS}
        )

    def dynamics(self) -> tuple[Dynamics, Dynamics, Dynamics, Dynamics]:
        """Each coordinate's dynamics, in the order ``(cx, cy, s, a)``."""
        groups = (self.pos, self.scale, self.aspect)
        return tuple(groups[g] for g in _GROUP_OF)

    def transition(
        self, dt: float, w: float, h: float, set_point: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(F, Q, u)`` over ``dt`` seconds for a box of size ``w × h``: ``x' = F x + u + noise(Q)``.

        ``set_point`` is ``(cx*, cy*, s*)`` (or None: no level reverts); ``u`` carries its pull.
        """
        # 1 µs steps: the cache sees the same step again instead of float dust.
        F, Qx, Qy, Qs, pull = _assembled(self, round(dt, 6), set_point is not None)
        Q = Qx * w**2 + Qy * h**2 + Qs
        u = np.zeros(12)
        if set_point is not None:
            u[:3] = pull * set_point
        return F, Q, u

    def measurement_noise(self, w: float, h: float) -> np.ndarray:
        """``R`` of ``z = (cx, cy, ln w, ln h)`` for a box of size ``w × h``."""
        return np.diag(
            [(self.meas_pos_std * w) ** 2, (self.meas_pos_std * h) ** 2, self.meas_size_std**2, self.meas_size_std**2]
        )

    def initial(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State and covariance from one measurement: the sum ``L + D`` is known to the measurement
        noise, its split is not (so level and deviation are negatively correlated); the velocity
        starts at zero with its stationary spread."""
        w, h = _size(z)
        c = _M_INV @ z
        r = _M_INV @ self.measurement_noise(w, h) @ _M_INV.T
        scales = (w, h, 1.0, 1.0)
        P = np.zeros((12, 12))
        P[:4, :4] = r
        for i, dyn in enumerate(self.dynamics()):
            dev, vel = (v * scales[i] ** 2 for v in dyn.stationary())
            L, D, V = _IDX[i]
            P[L, L] += dev
            P[D, D] = dev
            P[L, D] = P[D, L] = -dev
            P[V, V] = vel
        return np.concatenate([c, np.zeros(8)]), P

    def rate(self, x: np.ndarray, set_point: np.ndarray | None = None) -> np.ndarray:
        """The rate of change of ``c = (cx, cy, s, a)`` expected at state ``x`` (per second)."""
        out = np.empty(4)
        for i, dyn in enumerate(self.dynamics()):
            L, D, V = (float(x[j]) for j in _IDX[i])
            pull = (L - float(set_point[i])) / dyn.revert_tau_s if set_point is not None and i < 3 else 0.0
            out[i] = V - pull - D / dyn.dev_tau_s
        return out


@functools.lru_cache(maxsize=256)
def _assembled(model: MotionModel, dt: float, reverting: bool) -> tuple[np.ndarray, ...]:
    """The 12-state ``F``, the unit ``Q`` of the centre's x and y blocks and of the size blocks, and
    the set point's pull ``1 − F_LL`` of ``(cx, cy, s)``, over ``dt``."""
    F = np.zeros((12, 12))
    Qs = [np.zeros((12, 12)) for _ in range(3)]
    pull = np.zeros(3)
    for i, dyn in enumerate(model.dynamics()):
        revert = reverting and i < 3
        f, q = discretise(dyn, revert, dt)
        F[_BLOCK[i]] = f
        Qs[min(i, 2)][_BLOCK[i]] = q
        if revert:
            pull[i] = 1.0 - f[0, 0]
    for m in (F, *Qs, pull):
        m.setflags(write=False)
    return (F, *Qs, pull)


def _size(z: np.ndarray) -> tuple[float, float]:
    lo, hi = math.log(MIN_SIZE), math.log(MAX_SIZE)
    return math.exp(min(max(float(z[2]), lo), hi)), math.exp(min(max(float(z[3]), lo), hi))


def measurement(cx: float, cy: float, w: float, h: float) -> np.ndarray:
    """``z`` of a box: centre and log sizes (sizes floored at :data:`MIN_SIZE`)."""
    return np.array([cx, cy, math.log(max(w, MIN_SIZE)), math.log(max(h, MIN_SIZE))])


def set_point_of(cx: float, cy: float, area: float) -> np.ndarray:
    """The set point ``(cx*, cy*, s*)`` of a desired box centre and area (``s* = ½ ln area``)."""
    if not (math.isfinite(cx) and math.isfinite(cy) and math.isfinite(area) and area > 0):
        raise ValueError(f"a set point needs a finite centre and an area > 0, got ({cx}, {cy}, {area})")
    return np.array([cx, cy, 0.5 * math.log(area)])


_LOG_2PI = math.log(2.0 * math.pi)


@functools.cache
def _kalman_filter() -> type:
    """:class:`filterpy.kalman.KalmanFilter` with the innovation's log-likelihood (which the IMM
    weighs its models by) from ``slogdet`` and ``solve`` of ``S`` instead of
    ``scipy.stats.multivariate_normal`` (an eigendecomposition and argument checks): the same number
    (``tests/perception/test_filters.py``) in about a seventh of the time (23 µs against 155 µs on
    this project's 2-core machine). An ``S`` that is not positive definite falls back to
    filterpy's own."""
    from filterpy.kalman import KalmanFilter

    class Filter(KalmanFilter):
        @property
        def log_likelihood(self) -> float:
            if self._log_likelihood is None:
                y = np.ravel(self.y)
                sign, log_det = np.linalg.slogdet(self.S)
                if not sign > 0:
                    return KalmanFilter.log_likelihood.fget(self)
                d2 = float(y @ np.linalg.solve(self.S, y))
                self._log_likelihood = -0.5 * (d2 + log_det + len(y) * _LOG_2PI)
            return self._log_likelihood

    return Filter


class BoxFilter:
    """One target's Kalman filter (:class:`filterpy.kalman.KalmanFilter`, 12 states, 4 measurements).

    ``predict`` takes the real time step and an optional image shift of the centre (the follower's
    own turn: it moves the level, the whole scene); ``update`` returns the normalised innovation
    squared (NIS) of the measurement it folds in. ``set_point`` (see :func:`set_point_of`) is where
    the levels revert to; None: nowhere.
    """

    def __init__(self, model: MotionModel, z: np.ndarray, set_point: np.ndarray | None = None) -> None:
        self.model = model
        self.set_point = None if set_point is None else np.asarray(set_point, float)
        self.kf = _kalman_filter()(dim_x=12, dim_z=4)
        self.kf.H = H.copy()
        self.kf.B = np.eye(12)
        self.kf.x, self.kf.P = model.initial(np.asarray(z, float))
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
        """The expected measurement ``z = H x`` (of the current estimate unless ``x`` is given)."""
        return H @ (self.x if x is None else x)

    def size(self, x: np.ndarray | None = None) -> tuple[float, float]:
        """Box width and height of ``H x``, bounded to [:data:`MIN_SIZE`, :data:`MAX_SIZE`]."""
        return _size(self.mean(x))

    def rate(self, x: np.ndarray | None = None) -> np.ndarray:
        """Expected rate of change of ``(cx, cy, s, a)`` (per second)."""
        return self.model.rate(self.x if x is None else x, self.set_point)

    def _transition(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.model.transition(dt, *self.size(), self.set_point)

    # -- maths ---------------------------------------------------------------------------------
    def predicted(self, dt: float, shift: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
        """``(x, P)`` predicted ``dt`` seconds on, without changing the filter."""
        x, P = self.x.copy(), self.P.copy()
        if dt > 0:
            F, Q, u = self._transition(dt)
            x, P = F @ x + u, F @ P @ F.T + Q
        x[:2] += shift
        return x, P

    def predict(self, dt: float, shift: tuple[float, float] = (0.0, 0.0)) -> None:
        """Advance the filter ``dt`` seconds (``filterpy``'s predict with this step's ``F``, ``Q`` and ``u``)."""
        if dt > 0:
            F, Q, u = self._transition(dt)
            self.kf.predict(u=u, F=F, Q=Q)
        self.kf.x[:2] += shift

    def innovation(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residual ``z − H x`` and its covariance ``S``."""
        S = H @ self.P @ H.T + self.model.measurement_noise(*self.size())
        return np.asarray(z, float) - self.mean(), S

    def nis(self, z: np.ndarray) -> float:
        """Normalised innovation squared (the squared Mahalanobis distance) of ``z``."""
        y, S = self.innovation(z)
        return float(y @ np.linalg.solve(S, y))

    def update(self, z: np.ndarray) -> float:
        """Fold ``z`` in (filterpy's update, Joseph form); returns its NIS before the update."""
        d2 = self.nis(z)
        self.kf.update(np.asarray(z, float), R=self.model.measurement_noise(*self.size()))
        self.kf.P = 0.5 * (self.kf.P + self.kf.P.T)
        return d2


class ImmBoxFilter(BoxFilter):
    """Two :class:`MotionModel` filters mixed by :class:`filterpy.kalman.IMMEstimator`.

    A *quiet* model and a *jump* model whose levels wander ``jump_factor`` times faster: the box
    mostly keeps still and sometimes jumps (a limb swings into view, the camera lurches), which one
    Gaussian noise level cannot describe. The switching probabilities come from rates
    (``jump_rate_hz`` into a jump, ``settle_rate_hz`` out of it), so they follow the real time step.
    """

    def __init__(
        self,
        model: MotionModel,
        z: np.ndarray,
        set_point: np.ndarray | None = None,
        *,
        jump_factor: float,
        jump_rate_hz: float,
        settle_rate_hz: float,
    ) -> None:
        if not (jump_factor >= 1 and jump_rate_hz > 0 and settle_rate_hz > 0):
            raise ValueError(
                f"need jump_factor ≥ 1 and positive rates, got {jump_factor}, {jump_rate_hz}, {settle_rate_hz}"
            )
        super().__init__(model, z, set_point)
        self.models = (model, model.with_level_factor(jump_factor))
        self.rates = (jump_rate_hz, settle_rate_hz)
        from filterpy.kalman import IMMEstimator

        second = _kalman_filter()(dim_x=12, dim_z=4)
        second.H = H.copy()
        second.B = np.eye(12)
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
        # Both models share F and u (they differ in Q only), so the mixture predicts exactly as one filter with the mean Q.
        x, P = self.imm.x.copy(), self.imm.P.copy()
        if dt > 0:
            w, h = self.size()
            (F, Q0, u), (_, Q1, _) = (m.transition(dt, w, h, self.set_point) for m in self.models)
            mu = self.imm.mu
            x, P = F @ x + u, F @ P @ F.T + mu[0] * Q0 + mu[1] * Q1
        x[:2] += shift
        return x, P

    def predict(self, dt: float, shift: tuple[float, float] = (0.0, 0.0)) -> None:
        if dt > 0:
            w, h = self.size()
            u = None
            for f, m in zip(self.filters, self.models, strict=True):
                f.F, f.Q, u = m.transition(dt, w, h, self.set_point)
            self.imm.M = self._switching(dt)
            self.imm._compute_mixing_probabilities()  # with this step's switching matrix
            self.imm.predict(u=u)
        for arr in (*(f.x for f in self.filters), self.imm.x):
            arr[:2] += shift

    def update(self, z: np.ndarray) -> float:
        d2 = self.nis(z)
        R = self.model.measurement_noise(*self.size())
        for f in self.filters:
            f.R = R
        self.imm.update(np.asarray(z, float))
        for f in self.filters:
            f.P = 0.5 * (f.P + f.P.T)
        return d2
