"""Bad simulation values give a ConfigError that names the key (the CLI turns it into exit 2)."""

from __future__ import annotations

import pytest

from convoy.settings import ConfigError, build
from convoy.sim.settings import BodySettings, CameraSettings, SimulationSettings


def test_empty_tables_are_valid() -> None:
    assert build(SimulationSettings, {}) == SimulationSettings()
    assert build(BodySettings, {}) == BodySettings()
    assert build(CameraSettings, {}) == CameraSettings()


def test_a_full_table_builds() -> None:
    s = build(
        SimulationSettings,
        {
            "water": "3C",
            "background": "reef",
            "currents": {"velocity": [0.1, 0, 0], "profile_depths": [0, 10], "profile_factors": [1, 0.5]},
            "mission": {"manoeuvres": [{"kind": "turn", "yaw_rate": -0.2}, {"kind": "figure8"}], "loop": False},
            "effects": {"marine_snow": 2.0, "jpeg": False},
        },
    )
    assert s.mission.manoeuvres[0].yaw_rate == -0.2 and s.currents.profile_factors == (1.0, 0.5)


@pytest.mark.parametrize(
    ("cls", "table", "key"),
    [
        (SimulationSettings, {"water": "muddy"}, "simulation.water"),
        (SimulationSettings, {"background": "space"}, "simulation.background"),
        (SimulationSettings, {"physics_hz": 1}, "simulation.physics_hz"),
        (SimulationSettings, {"mission": {"manoeuvres": [{"kind": "hop"}]}}, "simulation.mission.manoeuvres[0].kind"),
        (
            SimulationSettings,
            {"mission": {"manoeuvres": [{"kind": "turn", "duration_s": -1}]}},
            "simulation.mission.manoeuvres[0].duration_s",
        ),
        (SimulationSettings, {"currents": {"sigma": [0, 0, -1]}}, "simulation.currents.sigma"),
        (SimulationSettings, {"currents": {"velocity": [1, 2]}}, "simulation.currents.velocity"),
        (SimulationSettings, {"currents": {"profile_depths": [5, 1], "profile_factors": [1, 1]}}, "profile_depths"),
        (SimulationSettings, {"depth_m": 30, "floor_depth_m": 10}, "floor_depth_m"),
        (SimulationSettings, {"spacing": 2}, "simulation.spacing"),
        (BodySettings, {"gait_hz": 5.0}, "body.gait_hz"),
        (BodySettings, {"appearance": "pink"}, "body.appearance"),
        (CameraSettings, {"hfov_deg": 200}, "camera.hfov_deg"),
    ],
)
def test_bad_values_name_the_key(cls, table, key) -> None:
    prefix = {SimulationSettings: "simulation", BodySettings: "body", CameraSettings: "camera"}[cls]
    with pytest.raises(ConfigError) as err:
        build(cls, table, source="topology/x.toml", prefix=prefix)
    msg = str(err.value)
    assert msg.startswith("topology/x.toml: ") and key in msg and "\n" not in msg
