"""The shipped deployment files parse and say what they must."""

from __future__ import annotations

import json

import pytest

from tests.conftest import ROOT

ZENOH = sorted((ROOT / "deploy" / "zenoh").glob("*.json5"))


@pytest.mark.parametrize("path", ZENOH, ids=lambda p: p.name)
def test_zenoh_configs_load_with_lease_1s_and_shm_off(path) -> None:
    import zenoh

    conf = zenoh.Config.from_file(str(path))
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 1000
    assert json.loads(conf.get_json("transport/shared_memory/enabled")) is False


def test_systemd_unit_runs_the_agent_and_stops_it_with_sigint() -> None:
    unit = (ROOT / "deploy" / "systemd" / "convoy-agent@.service").read_text()
    assert "convoy agent --config /opt/convoy/robots/%i.toml" in unit
    assert "KillSignal=SIGINT" in unit and "Restart=on-failure" in unit


def test_the_secured_unit_names_the_robots_key_files_and_joins_with_them() -> None:
    unit = (ROOT / "deploy" / "systemd" / "convoy-agent-secure@.service").read_text()
    assert "--secure /etc/convoy/fleet" in unit
    for name in ("fleet.json", "ca.crt", "%i.crt", "%i.key", "%i.json5"):
        assert name in unit, name
    assert "never ca.key" in unit and "RestartPreventExitStatus=2" in unit and "KillSignal=SIGINT" in unit


def test_hub_topology_launch_plan_starts_the_router_first() -> None:
    import argparse

    from convoy.cli.launch import plan

    args = argparse.Namespace(
        topology=ROOT / "topology" / "hub-5.toml",
        set=[],
        fleet=None,
        perception="off",
        log_level="INFO",
        no_world=False,
        shore=False,
    )
    children = plan(args)
    assert [c.name for c in children] == ["router", "aqua-0", "aqua-1", "aqua-2", "aqua-3", "aqua-4"]
    assert "--mode" in children[1].argv and "client" in children[1].argv
