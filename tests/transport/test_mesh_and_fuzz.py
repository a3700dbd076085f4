"""The mesh shape (neighbour links only) and fuzzed payloads on a fleet's keys (issue 2)."""

from __future__ import annotations

import random
import time
from collections.abc import Callable

import msgpack
import pytest

from convoy.shore.station import ShoreStation
from convoy.transport import NetworkOptions, open_session
from convoy.wire import State, encode, keys
from tests.conftest import ROOT, Processes, free_port_block, shore_once, wait_until
from tests.transport.hostile import with_nested_field
from tests.transport.test_chain import ROBOTS, freeze, pred_of, start_agent, wait_for

pytestmark = pytest.mark.zenoh


def start_mesh(
    procs: Processes, fleet: str, check: Callable[[ShoreStation], None] = lambda station: None
) -> tuple[int, dict]:
    """Five agents as Zenoh routers, each listening on its own port and connected to the one ahead;
    ``check`` runs with a shore (a client of the head) once the chain is whole. (base port, snapshot)."""

    def exited() -> list[str]:
        return [r for r in ROBOTS if procs.procs[r].poll() is not None]

    for _attempt in range(3):
        # Candidate ports only: each agent binds its own, and one taken meanwhile by another process
        # makes that agent exit with "Address already in use"; then the whole mesh starts again elsewhere.
        base = free_port_block(len(ROBOTS))
        for i, robot in enumerate(ROBOTS):
            net = ["--mode", "router", "--listen", f"tcp/127.0.0.1:{base + i}"]
            if i:
                net += ["--connect", f"tcp/127.0.0.1:{base + i - 1}"]
            start_agent(procs, fleet, robot, *net)
        with ShoreStation(mesh_shore(fleet, base)) as station:
            _, snap = wait_for(station, lambda s: s["chain"] == ROBOTS or exited(), 15.0)
            if exited():
                assert all("Address already in use" in procs.log(r) for r in exited()), procs.log(exited()[0])
                procs.close()
                continue
            check(station)
        return base, snap
    raise AssertionError("three blocks of ports were taken by other processes before the agents bound them")


def mesh_shore(fleet: str, base: int) -> NetworkOptions:
    return NetworkOptions(fleet=fleet, mode="client", connect=(f"tcp/127.0.0.1:{base}",))


def test_mesh_neighbours_only_and_shore_on_the_head_sees_all(procs: Processes, fleet: str) -> None:
    # Router-to-router links (the shore is a client and not counted): the ends have one neighbour,
    # the middle robots two, and nobody has a link to a robot that is not its neighbour.
    expected = {"aqua-0": 1, "aqua-1": 2, "aqua-2": 2, "aqua-3": 2, "aqua-4": 1}

    def links_as_expected(station: ShoreStation) -> None:
        def links() -> dict[str, float]:
            return {r: v.state.health["links"] for r, v in station.monitor.robots.items() if v.state is not None}

        wait_for(station, lambda s: links() == expected, 5.0)  # links are sampled once a second

    base, snap = start_mesh(procs, fleet, links_as_expected)
    assert [r["id"] for r in snap["robots"]] == ROBOTS
    # The CLI shore, linked to aqua-0 only, sees the whole chain too.
    out = shore_once(fleet, "--mode", "client", "--connect", f"tcp/127.0.0.1:{base}", "--expect", "5", "--timeout", "8")
    assert out["chain"] == ROBOTS
    for robot in ROBOTS:
        assert procs.stop(robot) == 0, procs.log(robot)


def test_a_frozen_mesh_robot_re_opens_on_its_own_port_and_the_chain_heals(procs: Processes, fleet: str) -> None:
    """aqua-2 relays for aqua-3 and aqua-4 (the shore hears them through it). Frozen past the lease it
    re-opens its sessions on its fixed listen port; the chain and the shore's view come back whole."""
    base, _ = start_mesh(procs, fleet)
    with ShoreStation(mesh_shore(fleet, base)) as station:
        wait_for(station, lambda s: s["chain"] == ROBOTS, 10.0)
        _, thawed = freeze(station, procs.procs["aqua-2"], lambda s: pred_of(s, "aqua-2") == "absent", 6.0)

        def fresh(s: dict) -> bool:
            views = station.monitor.robots
            return s["chain"] == ROBOTS and all(views[r].state.t > thawed for r in ROBOTS[2:])

        t_back, _ = wait_for(station, fresh, 10.0)
        assert station.monitor.robots["aqua-2"].state.health["reopens"] == 1
    assert "Address already in use" not in procs.log("aqua-2"), procs.log("aqua-2")
    print(f"mesh: aqua-2 and the robots behind it heard again {t_back:.2f} s after the thaw")
    assert t_back <= 3.0
    for robot in ROBOTS:
        assert procs.stop(robot) == 0, procs.log(robot)


def _fuzz_payloads(n: int, rng: random.Random) -> list[bytes]:
    valid = encode(State(sender="aqua-1", seq=1, t=1.0, rank=1, mode="following", predecessor="aqua-0"))
    out = []
    for i in range(n):
        kind = i % 5
        if kind == 4:  # nested 990–1,024 deep in a header or body field (msgpack's own limit is 1,024)
            field = rng.choice(["sender", "t", "health", "command", "mode", "rank"])
            out.append(with_nested_field(State(sender="aqua-1", seq=1, t=1.0), field, rng.randint(990, 1024)))
        elif kind == 0:
            out.append(rng.randbytes(rng.randint(0, 300)))
        elif kind == 1:
            b = bytearray(valid)
            for _ in range(rng.randint(1, 8)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            out.append(bytes(b))
        elif kind == 2:
            obj = msgpack.unpackb(valid)
            key = rng.choice(list(obj))
            obj[key] = rng.choice([None, float("nan"), -1, "x" * 100, [1] * 50, {"a": 1}, 1e300, True])
            out.append(msgpack.packb(obj))
        else:
            out.append(valid[: rng.randrange(len(valid))])
    return out


def test_ten_thousand_fuzzed_payloads_leave_the_chain_unchanged(procs: Processes, fleet: str) -> None:
    for robot in ROBOTS:
        start_agent(procs, fleet, robot)
    with ShoreStation(NetworkOptions(fleet=fleet)) as station:
        wait_for(station, lambda s: s["chain"] == ROBOTS, 10.0)
        rng = random.Random(7)
        payloads = _fuzz_payloads(10_000, rng)
        with open_session(NetworkOptions(fleet=fleet)) as s:
            # The fuzzer's session must have joined the peers before it publishes.
            wait_until(
                lambda: len(list(s.info.peers_zid())) >= len(ROBOTS) + 1, 10.0, "the fuzzer linked to every peer"
            )
            targets = [keys.robot_topic(fleet, r, t) for r in ROBOTS for t in ("state", "camera")]
            pubs = {k: s.declare_publisher(k) for k in targets}
            sent: dict[str, int] = {}
            for i, p in enumerate(payloads):
                key = targets[i % len(targets)]
                pubs[key].put(p)
                sent[key] = sent.get(key, 0) + 1
                if i % 100 == 0:
                    time.sleep(0.01)  # a fast but not instantaneous attacker
            for p in pubs.values():
                p.undeclare()

        def counted(snap: dict) -> bool:
            rx = {r["id"]: r["invalid_rx"] for r in snap["robots"]}
            return (
                all(
                    rx.get(f"aqua-{k}", 0) >= 0.9 * sent[keys.robot_topic(fleet, f"aqua-{k - 1}", "state")]
                    for k in range(1, 5)
                )
                and rx.get("aqua-0", 0) > 0
            )

        _, snap = wait_for(station, counted, 10.0)
        assert snap["chain"] == ROBOTS, snap
        invalid = {r["id"]: r["invalid_rx"] for r in snap["robots"]}
        # Every agent reads its own camera key (newest frame only: a ring, so it sees some of them) and,
        # but the head, every message on its predecessor's state key (a FIFO: each one is counted).
        assert all(v > 0 for v in invalid.values()), invalid
        for k in range(1, 5):
            on_pred = sent[keys.robot_topic(fleet, f"aqua-{k - 1}", "state")]
            assert invalid[f"aqua-{k}"] >= 0.9 * on_pred, (k, on_pred, invalid)
        assert station.monitor.robots["aqua-1"].invalid > 0  # the shore counted and dropped them too
    for robot in ROBOTS:
        assert procs.procs[robot].poll() is None, procs.log(robot)
        assert procs.stop(robot) == 0, procs.log(robot)
    assert "dropping invalid" in procs.log("aqua-1")


@pytest.mark.parametrize(
    "content, expected",
    [
        (None, "no such file"),
        ('id = "aqua-1"\nrank = "one"\n', "rank must be an integer, got 'one'"),
        ('id = "aqua-1"\nrank = 1\nwheels = 4\n', "unknown key wheels"),
        ('id = "aqua-1"\nrank = 1\n[servo]\ndesired_area = 3.0\n', "servo.desired_area must be ≤ 1, got 3.0"),
        ('id = "aqua 1"\nrank = 1\n', "robot name must be"),
        ('id = "aqua-1"\nrank = 1\nrole = "captain"\n', "role must be one of 'leader', 'follower', got 'captain'"),
        ("id = \n", "not valid TOML"),
    ],
    ids=["missing", "wrong-type", "unknown-key", "out-of-range", "bad-id", "bad-choice", "bad-toml"],
)
def test_bad_robot_config_exits_2_with_one_line(tmp_path, content: str | None, expected: str) -> None:
    from tests.conftest import run_convoy

    path = tmp_path / "robot.toml"
    if content is not None:
        path.write_text(content)
    out = run_convoy("agent", "--config", str(path), "--fleet", "x", "--perception", "off", timeout=30)
    assert out.returncode == 2, out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert str(path) in lines[0] and expected in lines[0], lines[0]


def test_rank_clash_in_a_topology_exits_2(tmp_path) -> None:
    from tests.conftest import run_convoy

    robots = tmp_path / "robots"
    topo = tmp_path / "topology"
    robots.mkdir()
    topo.mkdir()
    (robots / "a.toml").write_text('id = "a"\nrank = 0\nrole = "leader"\n')
    (robots / "b.toml").write_text('id = "b"\nrank = 0\n')
    (topo / "t.toml").write_text('name = "t"\nrobots = ["a", "b"]\n')
    out = run_convoy("launch", str(topo / "t.toml"), "--perception", "off", timeout=30)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "b.toml: rank 0 clashes with robot a" in lines[0], out.stderr


def test_set_override_reaches_the_config(tmp_path) -> None:
    from tests.conftest import run_convoy

    out = run_convoy(
        "agent",
        "--config",
        str(ROOT / "robots" / "aqua-1.toml"),
        "--set",
        "servo.rate_hz=-1",
        "--fleet",
        "x",
        "--perception",
        "off",
        timeout=30,
    )
    assert out.returncode == 2 and "servo.rate_hz must be > 0, got -1" in out.stderr


@pytest.mark.parametrize(
    "command, message",
    [
        (
            ["sim", "--topology", "topology/line-5.toml", "--set", "simulation.water=muddy"],
            "simulation.water must be one of",
        ),
        (
            ["world", "--topology", "topology/demo.toml", "--set", "simulation.currents.tau_s=-1"],
            "simulation.currents.tau_s must be > 0, got -1",
        ),
        (["launch", "topology/demo.toml", "--set", "simulation.depth_m=40"], "floor_depth_m"),
        (["world", "--topology", "topology/local-5.toml"], "has no [simulation] section"),
    ],
)
def test_bad_topology_values_exit_2_with_one_line(command: list[str], message: str) -> None:
    from tests.conftest import run_convoy

    out = run_convoy(*command, timeout=60)
    assert out.returncode == 2, (out.stdout, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], out.stderr
