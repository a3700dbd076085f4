"""Hostile input on a live fleet (issue 14): what an attacker with a plain Zenoh session can send.

Real processes on loopback; the attacker is this test's own session and uses no convoy code to
build its payloads beyond a valid message to mutate. Every agent, the shore and the world must
keep running, the chain must stay as it was, and what was refused must be counted.
"""

from __future__ import annotations

import json
import threading
import time

import cv2
import numpy as np
import pytest

from convoy.shore.station import ShoreStation
from convoy.transport import NetworkOptions, open_session
from convoy.wire import CameraFrame, CommandMsg, State, Telemetry, encode, keys
from tests.conftest import ROOT, Processes, wait_until
from tests.transport.hostile import Arrivals, image_bomb, rss_mb, with_nested_field
from tests.transport.test_chain import start_agent, wait_for

pytestmark = pytest.mark.zenoh

DEMO = ["aqua-0", "aqua-1", "aqua-2"]


def _last_json_line(text: str) -> dict:
    lines = [ln for ln in text.splitlines() if ln.startswith("{")]
    assert lines, text[-2000:]
    return json.loads(lines[-1])


def test_nested_payloads_on_every_key_take_nothing_down(procs: Processes, fleet: str) -> None:
    procs.start("world", "world", "--topology", str(ROOT / "topology" / "demo.toml"), "--fleet", fleet)
    for robot in DEMO:
        start_agent(procs, fleet, robot)
    procs.start("shore", "shore", "--fleet", fleet, "--format", "json", "--refresh", "0.5")
    t = time.time()
    valid = {
        "state": State(sender="aqua-0", seq=1, t=t, rank=0, role="leader", mode="leading"),
        "telemetry": Telemetry(sender="aqua-1", seq=1, t=t),
        "camera": CameraFrame(sender="world", seq=1, t=t, width=320, height=240, data=b"\xff\xd8"),
        "cmd": CommandMsg(sender="aqua-1", seq=1, t=t),
    }
    with ShoreStation(NetworkOptions(fleet=fleet)) as station:
        wait_for(station, lambda s: s["chain"] == DEMO, 20.0)
        with open_session(NetworkOptions(fleet=fleet)) as s:
            # The attacker's session must reach the world, the agents and both shores before it publishes.
            wait_until(
                lambda: len(list(s.info.peers_zid())) >= len(DEMO) + 3, 10.0, "the attacker linked to every peer"
            )
            sent = 0
            for depth in (1000, 990, 1023):
                for field in ("sender", "t", "rank", "health", "command", "mode"):
                    s.put(keys.robot_topic(fleet, "aqua-0", "state"), with_nested_field(valid["state"], field, depth))
                    sent += 1
                for robot in DEMO:
                    for topic in ("camera", "telemetry", "cmd"):
                        for field in ("sender", "seq"):
                            s.put(keys.robot_topic(fleet, robot, topic), with_nested_field(valid[topic], field, depth))
                time.sleep(0.2)  # in three bursts

        def counted(snap: dict) -> bool:
            rows = {r["id"]: r for r in snap["robots"]}
            return (
                "aqua-1" in rows
                and rows["aqua-1"]["invalid_rx"] >= sent
                and station.monitor.robots["aqua-0"].invalid >= sent
            )

        _, snap = wait_for(station, lambda s: s["chain"] == DEMO and counted(s), 10.0)
        # The head's successor read every one of them on its predecessor's key and counted them.
        rows = {r["id"]: r for r in snap["robots"]}
        assert rows["aqua-1"]["invalid_rx"] >= sent, (sent, rows)
        assert station.monitor.robots["aqua-0"].invalid >= sent  # the shore too
        assert station.monitor.robots["aqua-1"].invalid > 0  # its telemetry key
    for name in ["world", *DEMO, "shore"]:
        assert procs.procs[name].poll() is None, (name, procs.log(name)[-3000:])
    assert _last_json_line(procs.log("shore"))["chain"] == DEMO
    for name in [*DEMO, "shore", "world"]:
        assert procs.stop(name) == 0, procs.log(name)[-3000:]
    world_log = procs.log("world")
    assert "dropping invalid command" in world_log and "Traceback" not in world_log, world_log[-3000:]
    for robot in DEMO:
        assert "Traceback" not in procs.log(robot) and "RecursionError" not in procs.log(robot)


def test_alias_tokens_do_not_remove_the_real_robot(procs: Processes, fleet: str) -> None:
    for robot in DEMO:
        start_agent(procs, fleet, robot)
    with ShoreStation(NetworkOptions(fleet=fleet)) as station:
        wait_for(station, lambda s: s["chain"] == DEMO, 20.0)

        def relinks() -> dict[str, float]:
            return {r: station.monitor.robots[r].state.health["relinks"] for r in DEMO}

        before = relinks()  # start-up may cost a re-link or two (aqua-2 can see aqua-0 before aqua-1)
        with open_session(NetworkOptions(fleet=fleet)) as s:
            aliases = ["alive/01/aqua-1", "alive/000001/aqua-1", "alive/1/aqua-1", "alive/+1/aqua-1"]
            tokens = [s.liveliness().declare_token(f"convoy/{fleet}/{a}") for a in aliases]
            time.sleep(1.0)
            for tok in tokens:
                tok.undeclare()
            time.sleep(0.2)
        # Well past any debounce: the real aqua-1 is still in every roster (the agents' own links and
        # the shore's picture), and nobody re-linked.
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            station.poll()
            snap = station.monitor.snapshot(time.monotonic())
            assert snap["chain"] == DEMO, snap
            assert "aqua-1" in {r["id"] for r in snap["robots"]}
            time.sleep(0.05)
        after = relinks()
    assert after == before, (before, after)  # nobody re-linked because of the aliases
    for robot in DEMO:
        assert procs.stop(robot) == 0


def test_image_bombs_are_refused_from_the_header_and_state_keeps_10_hz(procs: Processes, fleet: str) -> None:
    import zenoh

    cfg = ROOT / "robots" / "aqua-1.toml"
    good = cv2.imencode(".jpg", np.full((240, 320, 3), 80, np.uint8))[1].tobytes()
    bombs = [image_bomb("png"), image_bomb("jpeg")]
    arrivals = Arrivals()
    with open_session(NetworkOptions(fleet=fleet)) as s:
        token = s.liveliness().declare_token(keys.alive(fleet, 0, "aqua-0"))  # someone ahead: it follows
        state_sub = s.declare_subscriber(keys.robot_topic(fleet, "aqua-1", "state"), arrivals)
        tele = s.declare_subscriber(keys.robot_topic(fleet, "aqua-1", "telemetry"), zenoh.handlers.RingChannel(64))
        cam = s.declare_publisher(keys.robot_topic(fleet, "aqua-1", "camera"))
        proc = procs.start("aqua-1", "agent", "--config", str(cfg), "--fleet", fleet)

        def frame(data: bytes, seq: int) -> bytes:
            return encode(CameraFrame(sender="world", seq=seq, t=time.time(), width=320, height=240, data=data))

        seq = 0
        deadline = time.monotonic() + 60
        while tele.try_recv() is None:  # perception is up and has stepped a good frame
            assert time.monotonic() < deadline and proc.poll() is None, procs.log("aqua-1")[-3000:]
            seq += 1
            cam.put(frame(good, seq))
            time.sleep(0.1)
        for _ in range(10):  # warm: a few more good frames before the baseline
            seq += 1
            cam.put(frame(good, seq))
            time.sleep(0.1)
        base = rss_mb(proc.pid)
        start = time.monotonic()
        peak = base
        for k in range(20):  # 10 s: a bomb every 0.5 s (PNG and JPEG in turn), good frames between
            seq += 1
            cam.put(frame(bombs[k % 2], seq))
            for _ in range(5):
                time.sleep(0.1)
                seq += 1
                cam.put(frame(good, seq))
                peak = max(peak, rss_mb(proc.pid))
        end = time.monotonic()
        gap = arrivals.max_gap(start, end)
        rate = sum(start <= t <= end for t in arrivals.times) / (end - start)
        growth = peak - base
        print(
            f"image bombs: RSS {base:.1f} -> peak {peak:.1f} MB (+{growth:.1f}), state {rate:.1f} Hz, "
            f"max gap {gap * 1e3:.0f} ms"
        )
        state_sub.undeclare()
        token.undeclare()
    assert proc.poll() is None, procs.log("aqua-1")[-3000:]
    assert growth < 30.0, (base, peak)
    assert gap < 0.2 and rate >= 9.0, (gap, rate)
    assert procs.stop("aqua-1") == 0


def test_a_flood_on_the_heads_state_key_is_counted_and_the_chain_holds(procs: Processes, fleet: str) -> None:
    for robot in DEMO:
        start_agent(procs, fleet, robot)
    with ShoreStation(NetworkOptions(fleet=fleet)) as station:
        wait_for(station, lambda s: s["chain"] == DEMO, 20.0)
        junk = with_nested_field(State(sender="aqua-0", seq=1, t=1.0), "health", 1000)
        stop = threading.Event()
        sent = [0]

        def flood() -> None:
            with open_session(NetworkOptions(fleet=fleet)) as s:
                pub = s.declare_publisher(keys.robot_topic(fleet, "aqua-0", "state"))
                wait_until(lambda: len(list(s.info.peers_zid())) >= len(DEMO), 10.0, "the flooder linked to the agents")
                t_end = time.monotonic() + 3.0
                while time.monotonic() < t_end and not stop.is_set():
                    for _ in range(100):
                        pub.put(junk)
                    sent[0] += 100
                    time.sleep(0.005)
                pub.undeclare()

        th = threading.Thread(target=flood)
        th.start()
        wrong = 0
        while th.is_alive():
            station.poll()
            wrong += station.monitor.snapshot(time.monotonic())["chain"] != DEMO
            time.sleep(0.05)
        th.join(timeout=10)
        _, snap = wait_for(station, lambda s: s["chain"] == DEMO, 5.0)
        rows = {r["id"]: r for r in snap["robots"]}
        a1 = station.monitor.robots["aqua-1"].state.health
    print(
        f"flood: {sent[0]} sent, aqua-1 counted {rows['aqua-1']['invalid_rx']} and dropped "
        f"{a1.get('queue_dropped')} from a full queue; chain wrong in {wrong} samples"
    )
    assert wrong == 0
    assert rows["aqua-1"]["invalid_rx"] + a1.get("queue_dropped", 0) >= 0.5 * sent[0], (sent, rows)
    for robot in DEMO:
        assert procs.procs[robot].poll() is None and procs.stop(robot) == 0, procs.log(robot)[-3000:]


@pytest.mark.slow
def test_a_spray_of_200000_made_up_robot_names_leaves_the_shore_where_it_was(procs: Processes, fleet: str) -> None:
    """Valid states under 200,000 invented names: the shore keeps no view of a name without a token."""
    start_agent(procs, fleet, "aqua-0")
    shore = procs.start("shore", "shore", "--fleet", fleet, "--format", "json", "--refresh", "1.0")
    with open_session(NetworkOptions(fleet=fleet)) as s:
        wait_until(lambda: '"chain": ["aqua-0"]' in procs.log("shore"), 30.0, "the shore sees aqua-0")
        base = rss_mb(shore.pid)
        peak = base
        t0 = time.monotonic()
        for i in range(200_000):
            name = f"ghost-{i}"
            s.put(keys.robot_topic(fleet, name, "state"), encode(State(sender=name, seq=1, t=time.time(), rank=7)))
            if i % 2000 == 0:
                peak = max(peak, rss_mb(shore.pid))
                time.sleep(0.01)
        spray_s = time.monotonic() - t0
        time.sleep(5.0)  # the shore has had 5 s to drain and forget: its RSS then, not at some lucky moment
        after = rss_mb(shore.pid)
    print(f"key spray: 200,000 names in {spray_s:.1f} s; shore RSS {base:.1f} -> peak {peak:.1f} -> {after:.1f} MB")
    assert shore.poll() is None, procs.log("shore")[-3000:]
    assert after - base < 20.0, (base, peak, after)
    assert _last_json_line(procs.log("shore"))["chain"] == ["aqua-0"]
    assert procs.stop("shore") == 0 and procs.stop("aqua-0") == 0
