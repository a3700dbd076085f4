"""The filter maths of the box tracker (``convoy.perception.filters``): exact discretisation, the set point."""

from __future__ import annotations

import math

import numpy as np
import pytest

from convoy.perception.filters import BoxFilter, Dynamics, MotionModel, discretise, measurement, set_point_of, van_loan
from convoy.perception.settings import TrackerSettings
from convoy.perception.tracker import model_of

DYN = Dynamics(level_std=0.1, vel_std=0.5, vel_tau_s=0.3, dev_std=0.05, dev_tau_s=0.8, revert_tau_s=2.0)


def model(**kw) -> MotionModel:
    aspect = Dynamics(0.1, 0.2, 0.5, 0.02, 0.5)
    return MotionModel(pos=DYN, scale=DYN, aspect=aspect, meas_pos_std=0.03, meas_size_std=0.03, **kw)


@pytest.mark.parametrize("reverting", [False, True])
def test_two_steps_are_one_step_of_their_sum(reverting: bool) -> None:
    """Exact discretisation: F and Q over dt1 + dt2 compose from dt1 and dt2 (no Euler error)."""
    f1, q1 = discretise(DYN, reverting, 0.05)
    f2, q2 = discretise(DYN, reverting, 0.12)
    f, q = discretise(DYN, reverting, 0.17)
    np.testing.assert_allclose(f, f2 @ f1, atol=1e-12)
    np.testing.assert_allclose(q, f2 @ q1 @ f2.T + q2, atol=1e-12)


def _dynamics_to_check() -> list[Dynamics]:
    shipped = model_of(TrackerSettings())
    return [
        DYN,
        shipped.pos,
        shipped.scale,
        shipped.aspect,
        Dynamics(0.05, 2.0, 0.05, 0.01, 0.2, revert_tau_s=30.0),  # fast velocity, slow pull
        Dynamics(0.2, 0.1, 5.0, 0.1, 3.0, revert_tau_s=0.2),  # slow velocity, fast pull
        Dynamics(0.1, 0.5, 1.0, 0.05, 0.5, revert_tau_s=1.005),  # rates within 1 %: Van Loan
    ]


def _reference(dyn: Dynamics, reverting: bool, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """F = exp(A dt) (3×3, contracting, so accurate) and Q = ∫ exp(A s) Qc exp(A s)ᵀ ds by adaptive
    quadrature: independent of both the closed form and Van Loan's 6×6 exponential, whose growing
    block loses digits when the velocity decays fast over a long step."""
    from scipy.integrate import quad_vec
    from scipy.linalg import expm

    a, qc = dyn.drift(reverting), dyn.diffusion()

    def integrand(t: float) -> np.ndarray:
        phi = expm(a * t)
        return (phi @ qc @ phi.T).ravel()

    q, _ = quad_vec(integrand, 0.0, dt, epsabs=1e-15, epsrel=1e-12)
    return expm(a * dt), q.reshape(3, 3)


@pytest.mark.parametrize("dyn", _dynamics_to_check())
@pytest.mark.parametrize("reverting", [False, True])
def test_the_closed_form_is_the_exact_discretisation(dyn: Dynamics, reverting: bool) -> None:
    """F and Q match an independent reference from a tenth of a millisecond to five seconds, and Van
    Loan's where its exponential keeps its digits (steps short against the velocity's decay)."""
    for dt in (1e-4, 1e-3, 0.0123, 1 / 30, 1 / 15 + 0.0017, 0.1, 0.5, 2.0, 5.0):
        f, q = discretise(dyn, reverting, dt)
        f_ref, q_ref = _reference(dyn, reverting, dt)
        scale = float(np.abs(q_ref).max())
        np.testing.assert_allclose(f, f_ref, rtol=1e-9, atol=1e-13, err_msg=f"F at dt={dt}")
        np.testing.assert_allclose(q, q_ref, rtol=1e-7, atol=1e-10 * scale, err_msg=f"Q at dt={dt}")
        assert np.all(np.linalg.eigvalsh(q) > 0), f"Q not positive definite at dt={dt}"
        if dt / dyn.vel_tau_s < 2.0:
            f_vl, q_vl = van_loan(dyn, reverting, dt)
            np.testing.assert_allclose(f, f_vl, rtol=1e-9, atol=1e-12, err_msg=f"F against Van Loan at dt={dt}")
            np.testing.assert_allclose(q, q_vl, rtol=1e-8, atol=1e-10 * scale, err_msg=f"Q against Van Loan at dt={dt}")


def test_swing_and_velocity_settle_to_their_stationary_spread() -> None:
    _, q = discretise(DYN, False, 60.0)
    assert q[1, 1] == pytest.approx(DYN.dev_std**2, rel=1e-6)
    assert q[2, 2] == pytest.approx(DYN.vel_std**2, rel=1e-6)


def test_with_a_set_point_the_prediction_goes_to_it_and_without_one_it_stays() -> None:
    z = measurement(0.2, 0.7, 0.1, 0.05)
    target = set_point_of(0.5, 0.5, 0.04)
    pulled = BoxFilter(model(), z, target)
    free = BoxFilter(model(), z)
    for f in (pulled, free):
        for _ in range(300):
            f.predict(0.1)
    cx, cy, lw, lh = pulled.mean()
    assert (cx, cy, 0.5 * (lw + lh)) == pytest.approx((0.5, 0.5, 0.5 * math.log(0.04)), abs=1e-6)
    assert 0.5 * (lw - lh) == pytest.approx(0.5 * math.log(2.0), abs=1e-9), "no set point holds the aspect"
    np.testing.assert_allclose(free.mean(), z, atol=1e-12)


def test_the_measured_box_is_the_sum_of_level_and_swing() -> None:
    f = BoxFilter(model(), measurement(0.4, 0.6, 0.2, 0.1))
    np.testing.assert_allclose(f.mean(), measurement(0.4, 0.6, 0.2, 0.1), atol=1e-12)
    assert f.size() == pytest.approx((0.2, 0.1))
    assert f.nis(measurement(0.4, 0.6, 0.2, 0.1)) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"level_std": 0.0}, "level_std must be a number > 0"),
        ({"vel_tau_s": -1.0}, "vel_tau_s must be a number > 0"),
        ({"dev_std": math.nan}, "dev_std must be a number > 0"),
        ({"vel_std": math.inf}, "vel_std must be a number > 0"),
    ],
)
def test_bad_dynamics_are_a_value_error_naming_the_parameter(kw: dict, message: str) -> None:
    base = {"level_std": 0.1, "vel_std": 0.5, "vel_tau_s": 0.3, "dev_std": 0.05, "dev_tau_s": 0.8}
    with pytest.raises(ValueError, match=message):
        Dynamics(**{**base, **kw})


def test_the_aspect_cannot_revert_and_the_noise_must_be_positive() -> None:
    with pytest.raises(ValueError, match="aspect cannot revert"):
        MotionModel(pos=DYN, scale=DYN, aspect=DYN, meas_pos_std=0.03, meas_size_std=0.03)
    with pytest.raises(ValueError, match="meas_pos_std"):
        MotionModel(pos=DYN, scale=DYN, aspect=Dynamics(0.1, 0.2, 0.5, 0.02, 0.5), meas_pos_std=0.0, meas_size_std=0.03)
    with pytest.raises(ValueError, match="set point"):
        set_point_of(0.5, 0.5, 0.0)


def test_the_fast_log_likelihood_is_filterpys() -> None:
    """The IMM weighs its models by each filter's log-likelihood: ours (slogdet) equals filterpy's
    (scipy's multivariate normal) on the same innovation, and a singular S still gets filterpy's."""
    from filterpy.kalman import KalmanFilter

    from convoy.perception.filters import H, _kalman_filter, preload

    preload()
    rng = np.random.default_rng(3)
    for _ in range(20):
        ours, theirs = _kalman_filter()(dim_x=12, dim_z=4), KalmanFilter(dim_x=12, dim_z=4)
        a = rng.normal(size=(12, 12))
        x, P, z = rng.normal(size=12), a @ a.T + 0.1 * np.eye(12), rng.normal(size=4)
        R = np.diag(rng.uniform(1e-4, 1e-2, 4))
        for f in (ours, theirs):
            f.H, f.x, f.P = H.copy(), x.copy(), P.copy()
            f.update(z.copy(), R=R)
        assert ours.log_likelihood == pytest.approx(theirs.log_likelihood, rel=1e-10, abs=1e-10)
        assert ours.likelihood == pytest.approx(theirs.likelihood, rel=1e-9)
    singular = _kalman_filter()(dim_x=12, dim_z=4)
    singular.y, singular.S = np.array([1.0, 1.0, 1.0, 0.0]), np.diag([1.0, 1.0, 1.0, 0.0])
    singular._log_likelihood = None  # as filterpy's update leaves it
    assert singular.log_likelihood == pytest.approx(-1.5 - 1.5 * math.log(2 * math.pi)), "filterpy's, on the support"


def test_the_imm_filter_matches_one_built_on_plain_filterpy() -> None:
    """A sequence of predicts and updates gives the same mixture with either likelihood."""
    from filterpy.kalman import KalmanFilter

    import convoy.perception.filters as filters
    from convoy.perception.filters import ImmBoxFilter

    filters.preload()
    rng = np.random.default_rng(5)
    steps = [
        (rng.uniform(0.05, 0.3), measurement(*rng.uniform(0.3, 0.7, 2), *rng.uniform(0.1, 0.2, 2))) for _ in range(30)
    ]

    def run() -> tuple[np.ndarray, np.ndarray]:
        f = ImmBoxFilter(
            model(), measurement(0.5, 0.5, 0.15, 0.15), jump_factor=4.0, jump_rate_hz=0.5, settle_rate_hz=2.0
        )
        for dt, z in steps:
            f.predict(dt)
            f.update(z)
        return f.x.copy(), f.imm.mu.copy()

    fast = run()
    original = filters._kalman_filter
    try:
        filters._kalman_filter = lambda: KalmanFilter
        plain = run()
    finally:
        filters._kalman_filter = original
    np.testing.assert_allclose(fast[0], plain[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fast[1], plain[1], rtol=1e-9, atol=1e-12)
