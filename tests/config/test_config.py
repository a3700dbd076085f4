from __future__ import annotations

from pathlib import Path

import pytest

from convoy.config import load_robot, load_topology
from convoy.settings import ConfigError
from tests.conftest import ROOT


@pytest.mark.parametrize("path", sorted((ROOT / "robots").glob("aqua-*.toml")), ids=lambda p: p.name)
def test_shipped_robot_configs_load(path: Path) -> None:
    r = load_robot(path)
    assert r.id == path.stem and r.rank == int(path.stem.split("-")[1])
    assert r.role == ("leader" if r.rank == 0 else "follower")


@pytest.mark.parametrize("path", sorted((ROOT / "topology").glob("*.toml")), ids=lambda p: p.name)
def test_shipped_topologies_load(path: Path) -> None:
    t = load_topology(path)
    assert [r.rank for r in t.robots] == sorted(r.rank for r in t.robots)
    assert t.robots[0].role == "leader"


def test_overrides_apply_per_robot_and_to_the_network() -> None:
    t = load_topology(
        ROOT / "topology" / "mesh-5.toml",
        ["aqua-2.servo.rate_hz=5", "network.base_port=7700", "robots.tracker.drop_after_s=1.5"],
    )
    assert t.network.base_port == 7700
    assert t.robots[2].servo.rate_hz == 5.0 and t.robots[1].servo.rate_hz == 10.0
    assert all(r.tracker.drop_after_s == 1.5 for r in t.robots)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["network.shape=ring"], "network.shape must be one of 'local', 'mesh', 'hub', got 'ring'"),
        (["network.base_port=80"], "network.base_port must be ≥ 1024, got 80"),
        (["network.colour=blue"], "unknown key network.colour"),
        (["fleet=a/b"], "fleet"),
    ],
)
def test_bad_topology_values_name_the_key(overrides: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("(", r"\(")):
        load_topology(ROOT / "topology" / "mesh-5.toml", overrides)


def test_robots_out_of_rank_order_are_refused(tmp_path: Path) -> None:
    (tmp_path / "t.toml").write_text('name = "t"\nrobots = ["../r1.toml", "../r0.toml"]\n')
    (tmp_path.parent / "r0.toml").write_text('id = "r0"\nrank = 0\nrole = "leader"\n')
    (tmp_path.parent / "r1.toml").write_text('id = "r1"\nrank = 1\n')
    with pytest.raises(ConfigError, match="head first in rank order"):
        load_topology(tmp_path / "t.toml")
