"""Maximum-likelihood fit of the box tracker's motion model (``convoy bench tracker --fit``).

The filter of :mod:`convoy.perception.filters` is linear-Gaussian in ``c = (cx, cy, s, a)`` and its
measurement noise is diagonal there, so given the box size its four coordinates are independent
filters of three states each (level, deviation, velocity). :func:`log_likelihood` runs those
filters over every detection sequence at once (a batch axis, numpy), with the transition matrices
of :mod:`convoy.perception.filters` (``tests/bench/test_tracker_fit.py`` checks that its
innovations are the filterpy filter's), and scores each detection by a two-component mixture:
either the target moved as the model says (the innovation is Gaussian with covariance ``S``), or
it jumped (probability ``jump_prob``: uniform over the box space, and the filter restarts on the
detection, as the tracker's re-acquisition does). A track also restarts after ``drop_after_s``
without detections. :func:`fit` maximises that likelihood over the motion settings (Nelder–Mead
in log space); the measurement noise stays what the detector's is.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize

from convoy.perception.filters import MAX_SIZE, MIN_SIZE, discretise
from convoy.perception.settings import TrackerSettings
from convoy.perception.tracker import model_of
from convoy.types import Box

JUMP_VOLUME = 21.0
"""Volume of the box space a jump lands in uniformly: cx, cy in [0, 1], ln w, ln h over about 4.6."""

MOTION_KEYS = tuple(
    f"{g}_{k}"
    for g, ks in (
        ("pos", ("level_std", "vel_std", "vel_tau_s", "dev_std", "dev_tau_s", "revert_tau_s")),
        ("scale", ("level_std", "vel_std", "vel_tau_s", "dev_std", "dev_tau_s", "revert_tau_s")),
        ("aspect", ("level_std", "vel_std", "vel_tau_s", "dev_std", "dev_tau_s")),
    )
    for k in ks
)
"""The settings :func:`fit` estimates (every parameter of the motion; not the measurement noise)."""

_M_INV = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 0.5, 0.5], [0, 0, 0.5, -0.5]])  # c = M⁻¹ z


@dataclass(frozen=True)
class Sequences:
    """Detection sequences on a common frame clock: ``z`` (B, T, 4) measurements ``(cx, cy, ln w, ln h)``,
    ``seen`` (B, T) where a detection is, ``dt`` the frame interval in seconds."""

    z: np.ndarray
    seen: np.ndarray
    dt: float

    @classmethod
    def of(cls, sequences: Sequence[dict[int, Box]], fps: float) -> Sequences:
        """From per-sequence ``{frame: detected box}`` maps (frames counted from any origin)."""
        spans = [(min(s), max(s)) for s in sequences if s]
        length = max(hi - lo + 1 for lo, hi in spans)
        z = np.zeros((len(spans), length, 4))
        seen = np.zeros((len(spans), length), bool)
        for i, (s, (lo, _)) in enumerate(zip((s for s in sequences if s), spans, strict=True)):
            for f, b in s.items():
                z[i, f - lo] = (b.cx, b.cy, math.log(max(b.w, 1e-3)), math.log(max(b.h, 1e-3)))
                seen[i, f - lo] = True
        return cls(z, seen, 1.0 / fps)


def _scales(x: np.ndarray) -> np.ndarray:
    """Per coordinate the unit its noise is in: the box width and height for the centre, 1 for the log sizes."""
    c = x[:, :, 0] + x[:, :, 1]
    lo, hi = math.log(MIN_SIZE), math.log(MAX_SIZE)
    out = np.ones(c.shape)
    out[:, 0] = np.exp(np.clip(c[:, 2] + c[:, 3], lo, hi))
    out[:, 1] = np.exp(np.clip(c[:, 2] - c[:, 3], lo, hi))
    return out


def log_likelihood(
    settings: TrackerSettings,
    seqs: Sequences,
    set_point: Box | None,
    jump_prob: float,
    *,
    horizon_weighted: bool = False,
) -> tuple[float, float, int]:
    """Mean negative log-likelihood per continued detection, the fraction of the model-explained
    ones whose NIS is within the 4-dof χ² 95 % bound, and their number.

    ``horizon_weighted`` counts each detection as many times as the frames it was predicted over
    (a detection after a 1 s gap weighs 30 at 30 fps): the likelihood then weighs the predictions
    as often as the tracker reports them, instead of mostly one frame ahead."""
    model = model_of(settings)
    dyns = model.dynamics()
    B, T = seqs.seen.shape
    c_all = np.einsum("ij,btj->bti", _M_INV, seqs.z)
    target = None
    if set_point is not None:
        target = np.array([set_point.cx, set_point.cy, 0.5 * math.log(set_point.area)])
    F = np.zeros((4, 3, 3))
    Q = np.zeros((4, 3, 3))
    u = np.zeros((4, 3))
    for i, dyn in enumerate(dyns):
        reverting = target is not None and i < 3
        F[i], Q[i] = discretise(dyn, reverting, round(seqs.dt, 6))
        if reverting:
            u[i, 0] = (1.0 - F[i, 0, 0]) * target[i]
    dev = np.array([d.dev_std**2 for d in dyns])
    vel = np.array([d.vel_std**2 for d in dyns])
    r = np.array([model.meas_pos_std**2, model.meas_pos_std**2, model.meas_size_std**2 / 2, model.meas_size_std**2 / 2])
    FT = np.swapaxes(F, 1, 2)
    x = np.zeros((B, 4, 3))
    P = np.zeros((B, 4, 3, 3))
    alive = np.zeros(B, bool)
    last = np.full(B, -np.inf)
    log_jump = math.log(jump_prob / JUMP_VOLUME)
    log_stay = math.log1p(-jump_prob)
    nll, n, explained, inside = 0.0, 0, 0, 0
    drop_frames = settings.drop_after_s / seqs.dt + 1e-6
    for t in range(T):
        # Q scales with the box before the step, R with the box predicted (as BoxFilter does).
        P = np.einsum("jab,njbc,jcd->njad", F, P, FT) + Q * (_scales(x) ** 2)[:, :, None, None]
        x = np.einsum("jab,njb->nja", F, x) + u
        level = x[:, :, 0] + x[:, :, 1]
        scale = _scales(x)
        alive &= (t - last) <= drop_frames
        seen = seqs.seen[:, t]
        if not seen.any():
            continue
        c = c_all[:, t]
        R = r * scale**2
        y = c - level
        S = P[:, :, 0, 0] + P[:, :, 1, 1] + 2 * P[:, :, 0, 1] + R
        d2 = (y * y / S).sum(1)
        log_g = -0.5 * (np.log(2 * np.pi * S).sum(1) + d2) + log_stay
        go_on = seen & alive
        weight = (t - last[go_on]) if horizon_weighted else 1.0
        nll -= float((weight * np.logaddexp(log_g[go_on], log_jump)).sum())
        n += int(np.sum(weight * np.ones(int(go_on.sum()))))
        stay = go_on & (log_g >= log_jump)
        explained += int(stay.sum())
        inside += int((d2[stay] <= 9.4877).sum())
        PH = P[:, :, :, 0] + P[:, :, :, 1]
        K = PH / S[:, :, None]
        x = np.where(stay[:, None, None], x + K * y[:, :, None], x)
        P = np.where(stay[:, None, None, None], P - K[:, :, :, None] * PH[:, :, None, :], P)
        start = seen & ~stay
        if start.any():
            w, h = np.exp(c[start, 2] + c[start, 3]), np.exp(c[start, 2] - c[start, 3])
            sc = np.ones((len(w), 4))
            sc[:, 0], sc[:, 1] = w, h
            x0 = np.zeros((len(w), 4, 3))
            x0[:, :, 0] = c[start]
            P0 = np.zeros((len(w), 4, 3, 3))
            d = dev * sc**2
            P0[:, :, 0, 0] = r * sc**2 + d
            P0[:, :, 1, 1] = d
            P0[:, :, 0, 1] = P0[:, :, 1, 0] = -d
            P0[:, :, 2, 2] = vel * sc**2
            x[start], P[start] = x0, P0
        alive |= seen
        last[seen] = t
    return nll / max(n, 1), inside / max(explained, 1), n


def fit(
    settings: TrackerSettings,
    seqs: Sequences,
    set_point: Box | None,
    *,
    keys: Sequence[str] = MOTION_KEYS,
    jump_prob: float = 0.04,
    horizon_weighted: bool = False,
    max_evals: int = 400,
    log: Callable[[str], None] | None = None,
) -> tuple[TrackerSettings, float, dict]:
    """The motion settings ``keys`` (of :data:`MOTION_KEYS`) and the jump probability of maximum
    likelihood, starting from ``settings`` and ``jump_prob``: ``(settings, jump_prob, info)``."""

    def unpack(theta: np.ndarray) -> tuple[TrackerSettings, float]:
        values = dict(zip(keys, np.exp(theta[:-1]).tolist(), strict=True))
        return replace(settings, **values), 1.0 / (1.0 + math.exp(-theta[-1]))

    evals = 0

    def objective(theta: np.ndarray) -> float:
        nonlocal evals
        evals += 1
        try:
            s, p = unpack(theta)
            value = log_likelihood(s, seqs, set_point, p, horizon_weighted=horizon_weighted)[0]
        except ValueError:  # a parameter left its range (a time constant of 0)
            return math.inf
        if log is not None and evals % 10 == 0:
            log(f"evaluation {evals}: mean negative log-likelihood {value:.5f}")
        return value

    theta0 = np.array([math.log(getattr(settings, k)) for k in keys] + [math.log(jump_prob / (1 - jump_prob))])
    res = minimize(
        objective,
        theta0,
        method="Nelder-Mead",
        options={"maxfev": max_evals, "xatol": 1e-3, "fatol": 1e-5, "adaptive": True},
    )
    best, p = unpack(res.x)
    nll, nis, n = log_likelihood(best, seqs, set_point, p, horizon_weighted=horizon_weighted)
    return best, p, {"nll": round(nll, 5), "nis_within_95": round(nis, 4), "detections": n, "evaluations": evals}
