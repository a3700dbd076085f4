"""Bodies, currents and missions: the physics a follower has to cope with."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from convoy.sim.currents import Current
from convoy.sim.mission import Mission
from convoy.sim.settings import BodySettings, CurrentSettings, ManoeuvreSettings, SimulationSettings
from convoy.sim.world import RobotSpec, World
from convoy.types import Command

CALM = SimulationSettings(currents=CurrentSettings(velocity=(0.0, 0.0, 0.0), sigma=(0.0, 0.0, 0.0)))


def _world(sim: SimulationSettings = CALM, n: int = 1, **body) -> World:
    specs = [RobotSpec(f"aqua-{i}", i, "leader" if i == 0 else "follower", BodySettings(**body)) for i in range(n)]
    return World(sim, specs, seed=3)


def test_robots_start_in_a_line_by_rank() -> None:
    w = World(CALM, [RobotSpec("b", 1), RobotSpec("a", 0, "leader"), RobotSpec("c", 2)], seed=0)
    xs = [w.pose(i).x for i in ("a", "b", "c")]
    assert xs == pytest.approx([0.0, -CALM.spacing_m, -2 * CALM.spacing_m])
    assert all(w.pose(i).depth == pytest.approx(CALM.depth_m) for i in ("a", "b", "c"))


def test_turning_in_place_without_current_stays_in_place() -> None:
    w = _world()
    for _ in range(200):
        w.step({"aqua-0": Command(yaw_rate=0.5)}, 0.1)
    p = w.pose("aqua-0")
    assert math.hypot(p.x, p.y) < 1e-9 and abs(p.z + CALM.depth_m) < 1e-9
    assert p.r == pytest.approx(0.5, rel=1e-3)


def test_held_command_reaches_its_speed_and_saturates() -> None:
    w = _world(max_forward=0.8)
    for _ in range(150):
        w.step({"aqua-0": Command(forward=2.0)}, 0.1)
    assert w.pose("aqua-0").u == pytest.approx(0.8, rel=1e-3)


def test_first_order_lag_time_constant() -> None:
    w = _world(tau_yaw=0.5)
    w.step({"aqua-0": Command(yaw_rate=0.4)}, 0.5)  # one time constant
    assert w.pose("aqua-0").r == pytest.approx(0.4 * (1 - math.exp(-1.0)), rel=0.03)


def test_no_new_command_for_half_a_second_coasts_to_a_stop() -> None:
    w = _world()
    w.step({"aqua-0": Command(forward=0.6)}, 0.05)
    for _ in range(99):  # refresh the command every 0.05 s for 5 s
        w.step({"aqua-0": Command(forward=0.6)}, 0.05)
    assert w.pose("aqua-0").u == pytest.approx(0.6, rel=0.02)
    for _ in range(100):  # then silence
        w.step({}, 0.1)
    assert abs(w.pose("aqua-0").u) < 0.01


def test_step_advances_time_exactly_and_is_deterministic() -> None:
    a, b = _world(SimulationSettings(), n=2), _world(SimulationSettings(), n=2)
    for w in (a, b):
        for _ in range(33):
            w.step({"aqua-0": Command(forward=0.5, yaw_rate=0.1)}, 0.033)
    assert a.time == pytest.approx(33 * 0.033)
    assert a.poses() == b.poses()


@pytest.mark.parametrize(
    ("velocity", "sigma", "tau"),
    [((0.1, -0.05, 0.0), (0.05, 0.02, 0.01), 5.0), ((0.0, 0.0, 0.0), (0.1, 0.1, 0.0), 2.0)],
)
def test_current_has_the_configured_mean_and_variance(velocity, sigma, tau) -> None:
    c = Current(CurrentSettings(velocity=velocity, sigma=sigma, tau_s=tau), np.random.default_rng(5))
    samples = []
    for _ in range(200_000):
        c.step(0.05)
        samples.append(c.velocity(5.0))
    s = np.array(samples)
    n_eff = len(s) * 0.05 / (2 * tau)  # effective independent samples of an OU process
    se = np.asarray(sigma) / math.sqrt(n_eff)
    assert np.all(np.abs(s.mean(axis=0) - velocity) <= 4 * se + 1e-12)
    assert s.std(axis=0) == pytest.approx(sigma, rel=0.1, abs=1e-12)


def test_current_depth_profile_scales_the_current() -> None:
    c = Current(
        CurrentSettings(
            velocity=(0.2, 0.0, 0.0), sigma=(0.0, 0.0, 0.0), profile_depths=(0.0, 10.0), profile_factors=(1.0, 0.0)
        ),
        np.random.default_rng(0),
    )
    assert c.velocity(5.0)[0] == pytest.approx(0.1)
    assert c.velocity(20.0)[0] == pytest.approx(0.0)


def test_a_still_body_drifts_with_the_current() -> None:
    sim = SimulationSettings(currents=CurrentSettings(velocity=(0.1, 0.05, 0.0), sigma=(0.0, 0.0, 0.0)))
    w = _world(sim)
    w.step({}, 10.0)
    p = w.pose("aqua-0")
    assert (p.x, p.y) == pytest.approx((1.0, 0.5), abs=1e-6)


def test_mission_is_repeatable_by_seed_and_differs_across_seeds() -> None:
    ts = np.arange(0, 300, 0.5)
    a, b, c = Mission(seed=4), Mission(seed=4), Mission(seed=5)
    ca = [a.command(t) for t in ts]
    assert ca == [b.command(t) for t in ts[::-1]][::-1]
    assert ca != [c.command(t) for t in ts]


def test_default_mission_is_gentle_enough_to_follow() -> None:
    m = Mission(seed=0)
    cmds = [m.command(t) for t in np.arange(0, 600, 0.05)]
    assert max(abs(c.yaw_rate) for c in cmds) <= 0.3
    speeds = [c.forward for c in cmds if m.manoeuvre_at(0) == "straight"]
    assert max(speeds) <= 0.8
    kinds = {m.manoeuvre_at(t) for t in np.arange(0, m.period_s, 1.0)}
    assert kinds == {"straight", "turn", "depth", "figure8", "waypoints"}
    # rates never step: consecutive commands differ by at most one ramp increment
    diffs = [abs(b.yaw_rate - a.yaw_rate) for a, b in zip(cmds, cmds[1:])]
    assert max(diffs) < 0.05


def test_waypoints_by_dead_reckoning_stay_within_radius() -> None:
    m = Mission(
        (ManoeuvreSettings(kind="waypoints", duration_s=300, speed=0.6, yaw_rate=0.3, count=5, radius_m=6.0),),
        seed=2,
        loop=False,
    )
    x = y = yaw = 0.0
    for t in np.arange(0, 300, 0.05):
        c = m.command(t)
        yaw += c.yaw_rate * 0.05
        x += c.forward * math.cos(yaw) * 0.05
        y += c.forward * math.sin(yaw) * 0.05
        assert math.hypot(x, y) < 6.0 + 3.0
    assert m.command(10_000).is_zero()


def test_figure8_returns_to_its_start() -> None:
    m = Mission(
        (ManoeuvreSettings(kind="figure8", speed=0.5, yaw_rate=0.25, jitter=0.0),), seed=0, loop=False, ramp_s=0.0
    )
    x = y = yaw = 0.0
    for t in np.arange(0, 4 * math.pi / 0.25 + 1, 0.05):
        c = m.command(t)
        yaw += c.yaw_rate * 0.05
        x += c.forward * math.cos(yaw) * 0.05
        y += c.forward * math.sin(yaw) * 0.05
    assert math.hypot(x, y) < 0.3


def test_a_body_rests_on_the_sea_floor_and_at_the_surface() -> None:
    """Driven down (or up) without end, a body stops at the floor (or the surface), never beyond."""
    sim = dataclasses.replace(CALM, floor_depth_m=6.0)
    w = _world(sim)
    for _ in range(600):
        w.step({"aqua-0": Command(vertical=-1.0, forward=0.3)}, 0.1)
    assert w.pose("aqua-0").depth == pytest.approx(6.0 - 0.2)
    for _ in range(600):
        w.step({"aqua-0": Command(vertical=1.0)}, 0.1)
    assert w.pose("aqua-0").depth == pytest.approx(0.0)
