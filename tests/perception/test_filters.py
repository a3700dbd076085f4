"""The filter maths of the box tracker (``convoy.perception.filters``): exact discretisation, the set point."""

from __future__ import annotations

import math

import numpy as np
import pytest

from convoy.perception.filters import BoxFilter, Dynamics, MotionModel, discretise, measurement, set_point_of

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
