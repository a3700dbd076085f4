"""``convoy fleet init`` and ``--secure`` through the command line: what they write, and bad input as one
line and exit code 2 (real processes, no network)."""

from __future__ import annotations

import argparse
import json
import shutil
import stat
from pathlib import Path

import pytest

from convoy.cli.launch import plan
from convoy.settings import ConfigError
from tests.conftest import ROOT, run_convoy

TOPOLOGY = str(ROOT / "topology" / "line-5.toml")


def one_line_exit_2(out, message: str, command: str = "fleet") -> None:
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert len(lines) == 1 and lines[0].startswith(f"convoy {command}") and message in lines[0], out.stderr


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fleet") / "line-5"
    done = run_convoy("fleet", "init", "--topology", TOPOLOGY, "--out", str(out), "--format", "json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == {
        "fleet": "line-5",
        "out": str(out),
        "nodes": ["aqua-0", "aqua-1", "aqua-2", "aqua-3", "aqua-4", "shore", "world"],
    }
    return out


def test_init_writes_a_ca_and_three_files_per_node(folder: Path) -> None:
    names = sorted(p.name for p in folder.iterdir())
    nodes = ["aqua-0", "aqua-1", "aqua-2", "aqua-3", "aqua-4", "shore", "world"]
    assert names == sorted(
        ["ca.crt", "ca.key", "fleet.json"] + [f"{n}{s}" for n in nodes for s in (".crt", ".key", ".json5")]
    )
    assert all(stat.S_IMODE((folder / n).stat().st_mode) == 0o600 for n in names if n.endswith(".key"))
    manifest = json.loads((folder / "fleet.json").read_text())
    assert manifest["fleet"] == "line-5" and manifest["shape"] == "local"
    assert manifest["nodes"]["aqua-3"] == {"role": "robot", "rank": 3}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--topology", "topology/nowhere.toml"), "topology/nowhere.toml: no such file"),
        (("--topology", TOPOLOGY, "--set", "network.shape=ring"), "network.shape must be one of"),
        (("--topology", TOPOLOGY, "--fleet", "a/b"), "--fleet: fleet name must be"),
        (("--topology", TOPOLOGY, "--days", "0"), "--days must be in [1, 3650], got 0"),
        (
            ("--topology", "topology/hub-5.toml", "--set", "network.hub_endpoint=udp/1.2.3.4:7447"),
            "network.hub_endpoint must be tcp/HOST:PORT or tls/HOST:PORT, got 'udp/1.2.3.4:7447'",
        ),
    ],
)
def test_a_bad_topology_is_one_line_and_exit_2(tmp_path: Path, args: tuple[str, ...], message: str) -> None:
    out = run_convoy("fleet", "init", *args, "--out", str(tmp_path / "f"))
    one_line_exit_2(out, message)
    assert not (tmp_path / "f").exists()


def test_an_existing_or_unwritable_folder_is_one_line_and_exit_2(tmp_path: Path, folder: Path) -> None:
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    one_line_exit_2(run_convoy("fleet", "init", "--topology", TOPOLOGY, "--out", str(folder)), "already exists")
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # not one key rewritten
    (tmp_path / "a-file").write_text("x")
    one_line_exit_2(
        run_convoy("fleet", "init", "--topology", TOPOLOGY, "--out", str(tmp_path / "a-file" / "f")),
        f"cannot create the folder: {tmp_path / 'a-file'} is not a folder",
    )
    one_line_exit_2(
        run_convoy("fleet", "init", "--topology", TOPOLOGY, "--out", "/proc/convoy/f"), "cannot create the folder"
    )


AGENT = ["agent", "--perception", "off"]


def test_an_agent_given_another_robots_key_is_one_line_and_exit_2(tmp_path: Path, folder: Path) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(folder, bad)
    shutil.copy2(folder / "aqua-3.crt", bad / "aqua-1.crt")
    shutil.copy2(folder / "aqua-3.key", bad / "aqua-1.key")
    out = run_convoy(*AGENT, "--config", "robots/aqua-1.toml", "--secure", str(bad))
    one_line_exit_2(out, f"{bad}/aqua-1.crt: the certificate is for 'aqua-3', not for robot 'aqua-1'", "agent")
    shutil.copy2(folder / "aqua-1.crt", bad / "aqua-1.crt")  # its certificate, aqua-3's key
    out = run_convoy(*AGENT, "--config", "robots/aqua-1.toml", "--secure", str(bad))
    one_line_exit_2(out, f"{bad}/aqua-1.key: not the key of {bad}/aqua-1.crt", "agent")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--set", "rank=3"), "rank 3, but fleet line-5"),
        (("--fleet", "other"), "--fleet other: "),
        (("--connect", "tcp/127.0.0.1:7447"), "--connect tcp/127.0.0.1:7447: a secured fleet links only over TLS"),
        (("--zenoh-config", "deploy/zenoh/mesh-robot.json5"), "--zenoh-config: not with --secure"),
    ],
)
def test_an_agent_outside_its_fleets_rules_is_one_line_and_exit_2(folder: Path, args, message: str) -> None:
    out = run_convoy(*AGENT, "--config", "robots/aqua-1.toml", "--secure", str(folder), *args)
    one_line_exit_2(out, message, "agent")


def test_other_nodes_refuse_a_folder_without_their_key(tmp_path: Path) -> None:
    out = tmp_path / "hub"
    done = run_convoy("fleet", "init", "--topology", "topology/hub-5.toml", "--out", str(out))
    assert done.returncode == 0, done.stderr
    one_line_exit_2(
        run_convoy("world", "--topology", "topology/demo.toml", "--secure", str(out)),
        "fleet hub-5 has no node 'world'",
        "world",
    )
    one_line_exit_2(run_convoy("router", "--secure", "/nowhere"), "--secure /nowhere: no such folder", "router")
    one_line_exit_2(run_convoy("shore", "--once", "--secure", str(tmp_path)), "not a fleet folder", "shore")


def _launch(topology: str, secure: Path, **kw) -> argparse.Namespace:
    base = dict(set=[], fleet=None, perception="off", log_level="INFO", no_world=False, shore=True)
    return argparse.Namespace(topology=ROOT / topology, secure=secure, **(base | kw))


def test_launch_gives_every_process_the_fleet_folder_and_no_plain_endpoint(tmp_path: Path, folder: Path) -> None:
    hub = tmp_path / "hub"
    assert run_convoy("fleet", "init", "--topology", "topology/hub-5.toml", "--out", str(hub)).returncode == 0
    children = plan(_launch("topology/hub-5.toml", hub))
    assert [c.name for c in children] == ["router", "aqua-0", "aqua-1", "aqua-2", "aqua-3", "aqua-4", "shore"]
    for c in children:
        assert c.argv[c.argv.index("--secure") + 1] == str(hub), c.argv
        assert not any(a.startswith("tcp/") for a in c.argv), c.argv
    world = plan(_launch("topology/line-5.toml", folder))
    assert "world" in [c.name for c in world]
    with pytest.raises(ConfigError, match="made for fleet 'line-5', not 'x'"):
        plan(_launch("topology/line-5.toml", folder, fleet="x"))
    with pytest.raises(ConfigError, match="made for the local shape, the topology's is hub"):
        plan(_launch("topology/hub-5.toml", folder, fleet="line-5"))
    with pytest.raises(ConfigError, match="made for robots"):
        plan(_launch("topology/line-5.toml", folder, set=["aqua-4.rank=7"]))
