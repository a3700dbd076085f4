"""A fault proxy: a TCP relay in front of one endpoint that cuts, delays, throttles and drops on demand.

This kernel has no netem (``notes/faults-and-scale.md``), so link faults are made in user space: a
Zenoh session connects to the proxy's port instead of the endpoint behind it (a fixed ``connect``
endpoint; a relay does not carry multicast scouting), and the proxy relays every byte both ways,
through the faults set at that moment:

- **cut** (``cut()`` … ``restore()``): the link goes silent, as an acoustic or optical link does when
  it fades. Bytes already in the relay and every byte sent during the cut are lost; each side learns
  of the cut only when its link lease runs out. New connections during the cut are refused (closed at
  once), so Zenoh keeps retrying and relinks within its retry period (≤ 0.5 s) of ``restore()``;
  connections silenced by the cut are closed at ``restore()`` (their streams have holes).
  ``cut(silent=False)`` closes every connection at once instead (a cable pulled).
- **delay** (``delay_s``): each chunk is held that long, each way (propagation delay).
- **throttle** (``rate_bps``, bits per second, 0 = none): each direction is one serial line shared
  by every connection of the proxy; a chunk leaves after the ones before it, at that rate. At most
  ``queue_bytes`` (8 KiB) wait per direction; beyond it the relay stops reading, and what it reads
  ahead (asyncio's buffer, the sockets' kernel receive buffers) is kept to a few KiB, so TCP's own
  back-pressure reaches the sender: a modem's bounded buffer (about 16 KiB in all, 2 s at 64 kbit/s),
  not seconds of hidden queue.
- **random drops** (``drop_per_s``): every open connection is closed at random at this rate.

``FaultProxy`` runs its asyncio loop on its own thread; its methods may be called from any thread
and take effect at once. ``control=(host, port)`` also serves a tiny line protocol so another process
can set faults at run time (``convoy faultproxy``, :func:`tell`): ``cut``, ``cut hard``, ``restore``,
``delay S``, ``rate BPS``, ``drop PER_S``, ``stats``; every reply is one JSON line.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import random
import socket
import threading
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = ["FaultProxy", "ProxyStats", "parse_hostport", "tell"]

READ_CHUNK = 65536
THROTTLED_CHUNK = 1024  # a throttled line moves small chunks, so one big write cannot leap the queue
MODEM_SOCKET_BUFFER = 4096  # SO_RCVBUF of a throttled line's sockets (the kernel's own queue, kept small)
READER_LIMIT = 4096  # asyncio reads ahead up to twice this into its own buffer: kept small for the same reason
DROP_TICK_S = 0.05
CONNECT_TIMEOUT_S = 5.0


def parse_hostport(text: str, what: str = "address") -> tuple[str, int]:
    """``HOST:PORT`` or ``tcp/HOST:PORT`` → (host, port); a ValueError names what was wrong."""
    body = text[4:] if text.startswith("tcp/") else text
    host, sep, port = body.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{what} must be HOST:PORT (or tcp/HOST:PORT) with a port in 0..65535, got {text!r}")
    return host, int(port)


@dataclass
class ProxyStats:
    """What the proxy has done so far (bytes count what was delivered to the other side)."""

    bytes_up: int = 0  # client → target
    bytes_down: int = 0  # target → client
    bytes_lost: int = 0  # read during a cut (or queued when it began) and never delivered
    accepted: int = 0
    refused: int = 0  # connections closed at once because the link was cut
    dropped: int = 0  # connections closed at random (drop_per_s)
    open: int = 0
    cut: bool = False
    delay_s: float = 0.0
    rate_bps: float = 0.0
    drop_per_s: float = 0.0


@dataclass
class _Line:
    """One direction of the link: a serial line shared by every connection (the throttle's clock)."""

    next_free: float = 0.0
    queued: int = 0
    space: asyncio.Event = field(default_factory=asyncio.Event)


class _Conn:
    def __init__(self, client_w: asyncio.StreamWriter, target_w: asyncio.StreamWriter) -> None:
        self.writers = (client_w, target_w)
        self.silenced = False  # cut while open: its bytes go nowhere; closed at restore()
        self.closed = False
        self.gone = asyncio.Event()  # set when closed: wakes the senders holding delayed bytes

    def abort(self) -> None:
        if not self.closed:
            self.closed = True
            self.gone.set()
            for w in self.writers:
                w.transport.abort()


class FaultProxy:
    """``with FaultProxy(target=("127.0.0.1", 7447)) as proxy``: connect to ``proxy.endpoint``.

    ``listen`` defaults to a free loopback port; ``seed`` makes the random drops repeatable.
    """

    def __init__(
        self,
        target: tuple[str, int],
        listen: tuple[str, int] = ("127.0.0.1", 0),
        *,
        delay_s: float = 0.0,
        rate_bps: float = 0.0,
        drop_per_s: float = 0.0,
        queue_bytes: int = 8192,
        control: tuple[str, int] | None = None,
        seed: int | None = None,
    ) -> None:
        if not queue_bytes >= 1:
            raise ValueError(f"queue_bytes must be ≥ 1, got {queue_bytes}")
        self.target = target
        self._listen = listen
        self._control_at = control
        self.queue_bytes = int(queue_bytes)
        self._stats = ProxyStats()
        self._rng = random.Random(seed)
        self._conns: set[_Conn] = set()
        self._control_writers: set[asyncio.StreamWriter] = set()
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="fault-proxy", daemon=True)
        self._servers: list[asyncio.base_events.Server] = []
        self._lines: dict[str, _Line] = {}
        self._drops: asyncio.Task | None = None
        self.port = 0
        self.control_port = 0
        self.set(delay_s=delay_s, rate_bps=rate_bps, drop_per_s=drop_per_s)

    # ----------------------------------------------------------------- public, any thread
    @property
    def endpoint(self) -> str:
        """The Zenoh endpoint to connect to instead of the target."""
        return f"tcp/{self._listen[0]}:{self.port}"

    def set(self, *, delay_s: float | None = None, rate_bps: float | None = None, drop_per_s: float | None = None):
        """Change the delay (s), the throttle (bit/s, 0 = none) or the random drop rate (1/s); at once."""
        for name, value in (("delay_s", delay_s), ("rate_bps", rate_bps), ("drop_per_s", drop_per_s)):
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number ≥ 0, got {value!r}")
            setattr(self._stats, name, float(value))
        return self

    def cut(self, silent: bool = True) -> None:
        """Cut the link (see the module docstring); ``silent=False`` closes every connection at once."""
        self._call(self._cut, silent)

    def restore(self) -> None:
        """End a cut: connections silenced by it are closed, new ones relay again."""
        self._call(self._restore)

    def stats(self) -> ProxyStats:
        """A copy of the counters and the faults in force."""
        return self._call(self._snapshot)

    def start(self) -> FaultProxy:
        """Listen (the port is known when this returns)."""
        self._thread.start()
        try:
            asyncio.run_coroutine_threadsafe(self._start_servers(), self._loop).result(timeout=10)
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        if not self._thread.is_alive():
            return
        with contextlib.suppress(Exception):
            asyncio.run_coroutine_threadsafe(self._stop(), self._loop).result(timeout=10)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=5)
        self._loop.close()

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _call(self, fn: Any, *args: Any) -> Any:
        async def run() -> Any:
            return fn(*args)

        return asyncio.run_coroutine_threadsafe(run(), self._loop).result(timeout=10)

    # ----------------------------------------------------------------- inside the loop
    async def _start_servers(self) -> None:
        self._lines = {"up": _Line(), "down": _Line()}
        self._drops = self._loop.create_task(self._random_drops())
        server = await asyncio.start_server(self._client, *self._listen, limit=READER_LIMIT)
        self.port = server.sockets[0].getsockname()[1]
        self._servers.append(server)
        if self._control_at is not None:
            ctl = await asyncio.start_server(self._control, *self._control_at)
            self.control_port = ctl.sockets[0].getsockname()[1]
            self._servers.append(ctl)

    def _cut(self, silent: bool) -> None:
        self._stats.cut = True
        for conn in list(self._conns):
            if silent:
                conn.silenced = True
            else:
                conn.abort()

    def _restore(self) -> None:
        self._stats.cut = False
        for conn in list(self._conns):
            if conn.silenced:
                conn.abort()

    def _snapshot(self) -> ProxyStats:
        self._stats.open = sum(1 for c in self._conns if not c.closed)
        return ProxyStats(**asdict(self._stats))

    async def _stop(self) -> None:
        """Close the servers and every connection, and let their tasks end (never cancelled mid-read:
        asyncio's stream callbacks would log the cancellation)."""
        for server in self._servers:
            server.close()
        for conn in list(self._conns):
            conn.abort()
        for w in list(self._control_writers):
            w.transport.abort()
        if self._drops is not None:
            self._drops.cancel()
        others = [t for t in asyncio.all_tasks(self._loop) if t is not asyncio.current_task()]
        if others:
            await asyncio.wait(others, timeout=2.0)

    async def _random_drops(self) -> None:
        last = self._loop.time()
        while True:
            await asyncio.sleep(DROP_TICK_S)
            now = self._loop.time()
            elapsed, last = now - last, now  # a loaded loop ticks late: the odds follow the real time
            rate = self._stats.drop_per_s
            if rate <= 0:
                continue
            p = 1.0 - math.exp(-rate * elapsed)
            for conn in list(self._conns):
                if not conn.closed and self._rng.random() < p:
                    self._stats.dropped += 1
                    conn.abort()

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if self._stats.cut:
            self._stats.refused += 1
            writer.transport.abort()
            return
        try:
            up_r, up_w = await asyncio.wait_for(
                asyncio.open_connection(*self.target, limit=READER_LIMIT), CONNECT_TIMEOUT_S
            )
        except (TimeoutError, OSError):
            writer.transport.abort()
            return
        for w in (writer, up_w):
            with contextlib.suppress(OSError):
                w.get_extra_info("socket").setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn = _Conn(writer, up_w)
        self._conns.add(conn)
        self._stats.accepted += 1
        try:
            await asyncio.gather(
                self._pump(conn, reader, up_w, "up", writer.get_extra_info("socket")),
                self._pump(conn, up_r, writer, "down", up_w.get_extra_info("socket")),
            )
        finally:
            conn.abort()
            self._conns.discard(conn)

    async def _pump(
        self, conn: _Conn, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, way: str, source: Any
    ) -> None:
        """Relay one direction of one connection through the faults (``source``: the socket read from)."""
        line = self._lines[way]
        default_rcvbuf = source.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) if source is not None else 0
        shrunk = False
        queue: deque[tuple[float, bytes]] = deque()
        ready = asyncio.Event()
        done = False

        async def send() -> None:
            while True:
                while not queue:
                    if done:
                        return
                    ready.clear()
                    await ready.wait()
                due, data = queue[0]
                delay = due - self._loop.time()
                if delay > 0 and not conn.closed:
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(conn.gone.wait(), delay)
                queue.popleft()
                line.queued -= len(data)
                line.space.set()
                if conn.silenced or conn.closed:
                    self._stats.bytes_lost += len(data)
                    continue
                try:
                    writer.write(data)
                    await writer.drain()
                except OSError:
                    conn.abort()
                    self._stats.bytes_lost += len(data)
                    continue
                if way == "up":
                    self._stats.bytes_up += len(data)
                else:
                    self._stats.bytes_down += len(data)

        sender = self._loop.create_task(send())
        try:
            while True:
                throttled = self._stats.rate_bps > 0
                if source is not None and throttled != shrunk:
                    # A throttled line is a modem with a bounded buffer: the kernel's receive buffer
                    # (128 KiB and more) would otherwise queue seconds of data before back-pressure.
                    with contextlib.suppress(OSError):
                        size = MODEM_SOCKET_BUFFER if throttled else default_rcvbuf // 2  # Linux doubles it
                        source.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
                    shrunk = throttled
                while throttled and line.queued >= self.queue_bytes and not conn.closed:
                    line.space.clear()
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(line.space.wait(), 0.1)
                data = await reader.read(THROTTLED_CHUNK if throttled else READ_CHUNK)
                if not data:
                    break
                if conn.silenced:
                    self._stats.bytes_lost += len(data)
                    continue
                now = self._loop.time()
                due = now
                rate = self._stats.rate_bps
                if rate > 0:
                    start = max(now, line.next_free)
                    line.next_free = start + len(data) * 8.0 / rate
                    due = line.next_free
                queue.append((due + self._stats.delay_s, data))
                line.queued += len(data)
                ready.set()
        except (OSError, asyncio.IncompleteReadError):
            pass
        finally:
            done = True
            ready.set()
        await sender
        if not conn.closed:
            with contextlib.suppress(OSError):
                writer.write_eof()

    async def _control(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._control_writers.add(writer)
        try:
            while line := await reader.readline():
                writer.write((json.dumps(self._command(line.decode(errors="replace").strip())) + "\n").encode())
                await writer.drain()
        except OSError:
            pass
        finally:
            self._control_writers.discard(writer)
            writer.close()

    def _command(self, text: str) -> dict[str, Any]:
        word, _, arg = text.partition(" ")
        try:
            if word == "cut":
                if arg not in ("", "hard"):
                    raise ValueError(f"cut takes nothing or 'hard', got {arg!r}")
                self._cut(silent=arg != "hard")
            elif word == "restore":
                self._restore()
            elif word in ("delay", "rate", "drop"):
                name = {"delay": "delay_s", "rate": "rate_bps", "drop": "drop_per_s"}[word]
                try:
                    value = float(arg)
                except ValueError:
                    raise ValueError(f"{word} needs a number, got {arg!r}") from None
                self.set(**{name: value})
            elif word != "stats":
                raise ValueError(
                    f"unknown command {word!r}; commands: cut [hard], restore, delay S, rate BPS, drop PER_S, stats"
                )
        except ValueError as exc:
            return {"ok": False, "error": str(exc)}
        return {"ok": True, **asdict(self._snapshot())}


def tell(control: tuple[str, int], command: str, timeout: float = 5.0) -> dict[str, Any]:
    """Send one command to a running proxy's control port; its JSON reply."""
    with socket.create_connection(control, timeout=timeout) as s:
        s.sendall(command.encode() + b"\n")
        buf = b""
        while not buf.endswith(b"\n"):
            chunk = s.recv(4096)
            if not chunk:
                break
            buf += chunk
    return json.loads(buf.decode())
