"""The fault proxy itself (convoy/transport/faults.py): relays bytes, cuts, delays, throttles, drops.

Each test talks through the proxy to an echo server on loopback and measures what the fault did.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import pytest

from convoy.transport.faults import FaultProxy, parse_hostport, tell
from tests.conftest import convoy_argv, free_port, run_convoy, wait_until


@pytest.fixture
def echo() -> Iterator[tuple[str, int]]:
    """A TCP echo server on a free loopback port."""
    srv = socket.create_server(("127.0.0.1", 0))
    conns: list[socket.socket] = []

    def serve() -> None:
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            conns.append(c)
            threading.Thread(target=lambda c=c: _echo(c), daemon=True).start()

    threading.Thread(target=serve, daemon=True).start()
    yield srv.getsockname()
    srv.close()
    for c in conns:
        c.close()


def _echo(c: socket.socket) -> None:
    try:
        while data := c.recv(65536):
            c.sendall(data)
    except OSError:
        pass


def _roundtrip(s: socket.socket, n: int) -> float:
    """Send n bytes, read n back; seconds it took."""
    t0 = time.monotonic()
    s.sendall(b"x" * n)
    got = 0
    while got < n:
        chunk = s.recv(65536)
        assert chunk, "connection closed"
        got += len(chunk)
    return time.monotonic() - t0


class _closed:
    """Accepts either way a closed socket reports itself: EOF or a reset."""

    def __enter__(self) -> None:
        return None

    def __exit__(self, kind, exc, tb) -> bool:
        return kind is None or issubclass(kind, ConnectionResetError)


def test_it_relays_every_byte_both_ways_and_counts_them(echo) -> None:
    with FaultProxy(echo) as proxy, socket.create_connection(("127.0.0.1", proxy.port), timeout=5) as s:
        for n in (1, 1000, 200_000):
            _roundtrip(s, n)
        stats = proxy.stats()
    assert stats.bytes_up == stats.bytes_down == 201_001
    assert stats.accepted == 1 and stats.bytes_lost == 0


def test_delay_holds_each_way(echo) -> None:
    with FaultProxy(echo, delay_s=0.2) as proxy, socket.create_connection(("127.0.0.1", proxy.port), timeout=5) as s:
        rtts = [_roundtrip(s, 100) for _ in range(3)]
        proxy.set(delay_s=0.0)
        fast = _roundtrip(s, 100)
    assert all(0.39 <= r <= 0.6 for r in rtts), rtts  # 200 ms out, 200 ms back
    assert fast < 0.1


def test_throttle_paces_each_direction_at_the_rate(echo) -> None:
    with (
        FaultProxy(echo, rate_bps=64_000) as proxy,
        socket.create_connection(("127.0.0.1", proxy.port), timeout=10) as s,
    ):
        took = _roundtrip(s, 16_000)  # 128 kbit: 2 s out; the echo comes back on the other line meanwhile
    assert 1.9 <= took <= 2.6, f"16 kB at 64 kbit/s took {took:.2f} s"


def test_a_silent_cut_loses_bytes_refuses_new_links_and_restore_closes_the_cut_ones(echo) -> None:
    with FaultProxy(echo) as proxy, socket.create_connection(("127.0.0.1", proxy.port), timeout=5) as s:
        _roundtrip(s, 10)
        proxy.cut()
        s.sendall(b"lost")
        s.settimeout(0.5)
        with pytest.raises(TimeoutError):
            s.recv(10)  # silence, not a close: the link lease is what notices
        with socket.create_connection(("127.0.0.1", proxy.port), timeout=5) as fresh:
            fresh.settimeout(2)
            assert fresh.recv(10) == b""  # refused: closed at once, so a client retries
        proxy.restore()
        s.settimeout(2)
        with _closed():
            assert s.recv(10) == b""
        with socket.create_connection(("127.0.0.1", proxy.port), timeout=5) as again:
            _roundtrip(again, 10)
        stats = proxy.stats()
    assert stats.bytes_lost == 4 and stats.refused == 1 and stats.accepted == 2 and not stats.cut


def test_a_hard_cut_closes_at_once(echo) -> None:
    with FaultProxy(echo) as proxy, socket.create_connection(("127.0.0.1", proxy.port), timeout=5) as s:
        _roundtrip(s, 10)
        proxy.cut(silent=False)
        s.settimeout(2)
        with _closed():
            assert s.recv(10) == b""


def test_random_drops_close_connections_at_about_the_rate(echo) -> None:
    with FaultProxy(echo, seed=1) as proxy:
        socks = [socket.create_connection(("127.0.0.1", proxy.port), timeout=5) for _ in range(20)]
        wait_until(lambda: proxy.stats().open == 20, 5.0, "20 connections open")
        proxy.set(drop_per_s=1.0)
        time.sleep(1.0)
        proxy.set(drop_per_s=0.0)
        dropped = proxy.stats().dropped
        for s in socks:
            s.close()
    # P(dropped within 1 s) = 1 - e^-1 = 0.63 each: 12.6 of 20 expected; a fixed seed, so no flake
    assert 6 <= dropped <= 19, dropped


def test_the_control_socket_and_the_cli_set_faults_at_run_time(echo, procs) -> None:
    with FaultProxy(echo, control=("127.0.0.1", 0)) as proxy:
        ctl = ("127.0.0.1", proxy.control_port)
        assert tell(ctl, "delay 0.25")["delay_s"] == 0.25
        assert tell(ctl, "rate 64000")["rate_bps"] == 64000
        assert tell(ctl, "cut")["cut"] is True and tell(ctl, "restore")["cut"] is False
        bad = tell(ctl, "delay soon")
        assert bad == {"ok": False, "error": "delay needs a number, got 'soon'"}
        assert tell(ctl, "drop -1")["ok"] is False
        out = run_convoy("faultproxy", "--tell", f"127.0.0.1:{proxy.control_port}", "stats", timeout=30)
        assert out.returncode == 0 and '"delay_s": 0.25' in out.stdout, out.stderr
    # A proxy started by the CLI relays too.
    port, ctl_port = free_port(), free_port()
    procs.supervisor.start(
        "proxy",
        convoy_argv(
            "faultproxy",
            "--listen",
            f"127.0.0.1:{port}",
            "--target",
            f"{echo[0]}:{echo[1]}",
            "--control",
            f"127.0.0.1:{ctl_port}",
            "--delay-ms",
            "100",
        ),
        log=procs.tmp / "proxy.log",
    )

    def connect() -> socket.socket | None:
        try:
            return socket.create_connection(("127.0.0.1", port), timeout=5)
        except OSError:
            return None

    _, s = wait_until(connect, 20.0, "the CLI proxy listening", interval=0.1)
    with s:
        assert 0.19 <= _roundtrip(s, 10) <= 0.5
    assert tell(("127.0.0.1", ctl_port), "stats")["bytes_up"] == 10
    assert procs.stop("proxy") == 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--listen", "127.0.0.1", "--target", "127.0.0.1:1"], "--listen must be HOST:PORT"),
        (["--listen", "127.0.0.1:1"], "--target is required"),
        (["--listen", "127.0.0.1:0", "--target", "127.0.0.1:1", "--delay-ms", "-5"], "--delay-ms must be a finite"),
        (["--listen", "127.0.0.1:0", "--target", "127.0.0.1:1", "--rate-kbit", "nan"], "--rate-kbit must be a finite"),
        (["--tell", "127.0.0.1:1"], "--tell needs a command"),
        (["--tell", "127.0.0.1:1", "stats"], "cannot reach a fault proxy there"),
        (["stats"], "commands go with --tell"),
    ],
)
def test_bad_usage_is_one_line_and_exit_2(argv: list[str], message: str) -> None:
    out = run_convoy("faultproxy", *argv, timeout=30)
    assert out.returncode == 2 and message in out.stderr and out.stderr.count("\n") == 1, out.stderr


def test_parse_hostport() -> None:
    assert parse_hostport("tcp/127.0.0.1:7447") == ("127.0.0.1", 7447)
    assert parse_hostport("localhost:0") == ("localhost", 0)
    for bad in ("7447", "host:", ":7447", "host:70000", "host:x"):
        with pytest.raises(ValueError, match="HOST:PORT"):
            parse_hostport(bad)
