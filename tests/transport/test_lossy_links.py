"""The hub shape over lossy links (issue 14): robots in a network namespace, the hub router and the
shore on this side, packets on the hub links dropped at random (iptables; no netem here)."""

from __future__ import annotations

import contextlib
import socket
import time

import pytest

from convoy.shore.station import ShoreStation
from convoy.transport import NetworkOptions
from tests.conftest import Processes, free_port, wait_until
from tests.transport import netns
from tests.transport.test_chain import ROBOTS, start_agent, wait_for

pytestmark = [pytest.mark.zenoh, pytest.mark.slow]

WHY = netns.unavailable()
LEASE_MS = 5000  # see the README network section: rides out 20% loss; a frozen robot is noticed after lease + debounce
DEBOUNCE_MS = 2500


def _accepts(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


def _watch(station: ShoreStation, seconds: float) -> dict:
    """Sample the shore's chain every 50 ms: share of time it was wrong, the longest wrong stretch, and
    the re-links the robots made meanwhile."""

    def relinks() -> float:
        return sum(station.monitor.robots[r].state.health["relinks"] for r in ROBOTS)

    before = relinks()
    t0 = time.monotonic()
    samples = wrong = 0
    longest = 0.0
    since: float | None = None
    while (now := time.monotonic()) - t0 < seconds:
        station.poll()
        ok = station.monitor.snapshot(now)["chain"] == ROBOTS
        samples += 1
        if ok:
            since = None
        else:
            wrong += 1
            since = now if since is None else since
            longest = max(longest, now - since)
        time.sleep(0.05)
    time.sleep(0.5)
    station.poll()
    return {
        "wrong_share": wrong / max(samples, 1),
        "longest_wrong_s": longest,
        "relinks": relinks() - before,
        "samples": samples,
    }


@pytest.mark.skipif(WHY is not None, reason=f"lossy links need a namespace and iptables: {WHY}")
@pytest.mark.parametrize("loss, delay_s", [(0.2, 0.0), (0.05, 0.2)], ids=["20%-loss", "5%-loss-200ms"])
def test_random_loss_on_the_hub_links_barely_moves_the_chain(
    procs: Processes, fleet: str, loss: float, delay_s: float
) -> None:
    with contextlib.ExitStack() as stack:
        ns = stack.enter_context(netns.LossyNamespace(loss=0.0))
        port, shore_port = free_port(), free_port()
        hub = f"tcp/{ns.host_ip}:{port}"
        procs.start(
            "router",
            "router",
            "--listen",
            f"tcp/127.0.0.1:{port}" if delay_s else hub,
            "--listen",
            f"tcp/127.0.0.1:{shore_port}",
        )  # the shore's own, loss-free link
        if delay_s:  # the robots reach the router through a relay holding every chunk delay_s, both ways
            stack.enter_context(netns.DelayRelay((ns.host_ip, port), ("127.0.0.1", port), delay_s))
        wait_until(lambda: _accepts("127.0.0.1", shore_port), 20.0, "the router listening")
        cfg = [f"--cfg=transport/link/tx/lease:{LEASE_MS}", "--debounce-ms", str(DEBOUNCE_MS)]
        for robot in ROBOTS:
            start_agent(procs, fleet, robot, "--mode", "client", "--connect", hub, *cfg, prefix=ns.prefix)
        shore = NetworkOptions(
            fleet=fleet,
            mode="client",
            connect=(f"tcp/127.0.0.1:{shore_port}",),
            lease_ms=LEASE_MS,
            debounce_ms=DEBOUNCE_MS,
        )
        with ShoreStation(shore) as station:
            wait_for(station, lambda s: s["chain"] == ROBOTS, 30.0)
            ns.set_loss(loss)
            seconds = 60.0 if loss >= 0.2 else 30.0
            result = _watch(station, seconds)
            ns.set_loss(0.0)
        print(f"{loss:.0%} loss, {delay_s * 1e3:.0f} ms delay for {seconds:.0f} s: {result}")
        for robot in ROBOTS:
            assert procs.procs[robot].poll() is None, procs.log(robot)[-2000:]
        if loss >= 0.2:
            assert result["wrong_share"] < 0.05 and result["longest_wrong_s"] <= 2.0, result
        else:
            assert result["wrong_share"] == 0 and result["relinks"] == 0, result
        for robot in ROBOTS:
            procs.stop(robot)
