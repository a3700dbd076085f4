"""Water optics: the Jerlov types, the continuum between them, and the test waters it keeps away from."""

from __future__ import annotations

import math

import numpy as np
import pytest

from convoy.sim.settings import WATER_TYPES
from convoy.sim.water import Water


def _same(a: Water, b: Water) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("beta_d", "beta_b", "albedo", "kd"))


@pytest.mark.parametrize("name", WATER_TYPES)
def test_a_type_is_either_end_of_its_segments(name):
    assert _same(Water.between(name, name, 0.7), Water.of_type(name))
    assert _same(Water.between(name, "9C", 0.0), Water.of_type(name))
    end = Water.between("1C", name, 1.0)
    assert np.allclose(end.beta_b, Water.of_type(name).beta_b) and np.allclose(end.kd, Water.of_type(name).kd)


def test_between_goes_smoothly_from_one_type_to_the_next_and_beyond():
    vis = [Water.between("7C", "9C", t).visibility_m() for t in np.linspace(0.0, 1.3, 14)]
    assert vis[0] == pytest.approx(Water.of_type("7C").visibility_m())
    assert vis[10] == pytest.approx(Water.of_type("9C").visibility_m())
    assert all(b < a for a, b in zip(vis, vis[1:]))  # murkier all the way, past 9C too
    assert Water.between("7C", "9C", 0.5).name == "7C~9C@0.50"


def test_between_names_what_is_wrong():
    with pytest.raises(ValueError, match="water type must be one of"):
        Water.between("7C", "11C", 0.5)
    with pytest.raises(ValueError, match="turbidity must be > 0"):
        Water.between("7C", "9C", 0.5, turbidity=0.0)
    with pytest.raises(ValueError, match=r"t must be in \[-1, 2\]"):
        Water.between("7C", "9C", 3.0)


def test_continuum_is_reproducible_covers_the_series_and_avoids_the_test_waters():
    avoid = ("IA", "III", "5C")
    draws = [Water.continuum(np.random.default_rng([4, i]), avoid=avoid) for i in range(400)]
    again = [Water.continuum(np.random.default_rng([4, i]), avoid=avoid) for i in range(400)]
    assert all(_same(a, b) and a.name == b.name for a, b in zip(draws, again))
    segments = {w.name.split("@")[0] for w in draws}
    assert {"IB~II", "II~III", "1C~3C", "5C~7C", "7C~9C"} <= segments
    assert any(w.name.startswith("7C~9C@1.") for w in draws)  # beyond the murkiest type
    refs = [Water.of_type(n) for n in avoid]
    for w in draws:
        for ref in refs:
            ratios = np.concatenate([w.beta_d / ref.beta_d, w.beta_b / ref.beta_b])
            assert np.max(np.abs(np.log(ratios))) >= math.log(1.25)
    vis = np.array([w.visibility_m() for w in draws])
    assert vis.min() < Water.of_type("9C").visibility_m() and vis.max() > 20


def test_continuum_that_cannot_avoid_says_so():
    with pytest.raises(ValueError, match="no water outside a factor 100"):
        Water.continuum(np.random.default_rng(0), avoid=("II", "5C"), factor=100.0)
