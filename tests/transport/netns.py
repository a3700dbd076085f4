"""A network namespace joined to this host by a veth pair, with random packet loss (iptables).

This kernel has no netem (``notes/faults-and-scale.md``): loss is netfilter's ``statistic`` match
(``-m statistic --mode random --probability p -j DROP``) on the namespace's INPUT and OUTPUT, so
every packet crossing the link, either way, is dropped with probability p. Processes run inside
with ``prefix`` (``ip netns exec NAME``). :func:`unavailable` says why it cannot be done here.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import uuid


def _run(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, timeout=10)


def unavailable() -> str | None:
    """Why a lossy namespace cannot be made on this machine (None if it can)."""
    if os.geteuid() != 0:
        return "needs root (network namespaces and iptables)"
    for tool in ("ip", "iptables"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (apt-get install iptables iproute2)"
    probe = f"cvp{uuid.uuid4().hex[:6]}"
    try:
        out = _run("ip", "netns", "add", probe)
        if out.returncode != 0:
            return f"cannot create a network namespace: {out.stderr.strip()}"
        out = _run(
            "ip",
            "netns",
            "exec",
            probe,
            "iptables",
            "-A",
            "OUTPUT",
            "-m",
            "statistic",
            "--mode",
            "random",
            "--probability",
            "0.1",
            "-j",
            "DROP",
        )
        if out.returncode != 0:
            return f"iptables statistic match unavailable: {out.stderr.strip()}"
    finally:
        _run("ip", "netns", "del", probe)
    return None


class LossyNamespace:
    """``with LossyNamespace(loss=0.2) as ns``: ``ns.host_ip`` (this side), ``ns.prefix`` (run inside)."""

    def __init__(self, loss: float) -> None:
        tag = uuid.uuid4().hex[:6]
        self.name = f"cv{tag}"
        self.veth_host, self.veth_ns = f"vh{tag}", f"vn{tag}"
        octet = int(tag[:2], 16) % 200 + 20
        self.host_ip, self.ns_ip = f"10.231.{octet}.1", f"10.231.{octet}.2"
        self.loss = loss

    @property
    def prefix(self) -> tuple[str, ...]:
        return ("ip", "netns", "exec", self.name)

    def set_loss(self, loss: float) -> None:
        """Replace the drop rules (0: none)."""
        for chain in ("INPUT", "OUTPUT"):
            _run(*self.prefix, "iptables", "-F", chain)
            if loss > 0:
                self._check(
                    *self.prefix,
                    "iptables",
                    "-A",
                    chain,
                    "-m",
                    "statistic",
                    "--mode",
                    "random",
                    "--probability",
                    str(loss),
                    "-j",
                    "DROP",
                )
        self.loss = loss

    @staticmethod
    def _check(*argv: str) -> None:
        out = _run(*argv)
        if out.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)}: {out.stderr.strip()}")

    def __enter__(self) -> LossyNamespace:
        c = self._check
        c("ip", "netns", "add", self.name)
        try:
            c("ip", "link", "add", self.veth_host, "type", "veth", "peer", "name", self.veth_ns)
            c("ip", "link", "set", self.veth_ns, "netns", self.name)
            c("ip", "addr", "add", f"{self.host_ip}/24", "dev", self.veth_host)
            c("ip", "link", "set", self.veth_host, "up")
            c(*self.prefix, "ip", "addr", "add", f"{self.ns_ip}/24", "dev", self.veth_ns)
            c(*self.prefix, "ip", "link", "set", self.veth_ns, "up")
            c(*self.prefix, "ip", "link", "set", "lo", "up")
            self.set_loss(self.loss)
        except Exception:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        _run("ip", "link", "del", self.veth_host)
        _run("ip", "netns", "del", self.name)


class DelayRelay:
    """A TCP relay that holds every chunk ``delay_s`` before passing it on, both ways (no netem here).

    ``with DelayRelay(listen=(host, port), target=(host, port), delay_s=0.2)``; runs on its own thread.
    """

    def __init__(self, listen: tuple[str, int], target: tuple[str, int], delay_s: float) -> None:
        import asyncio
        import threading

        self.listen, self.target, self.delay_s = listen, target, delay_s
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True)
        self._server = None

    async def _pipe(self, reader, writer) -> None:  # type: ignore[no-untyped-def]
        import asyncio

        queue: asyncio.Queue = asyncio.Queue()

        async def send() -> None:
            while (item := await queue.get()) is not None:
                due, data = item
                await asyncio.sleep(max(0.0, due - self._loop.time()))
                writer.write(data)
                await writer.drain()
            writer.close()

        sender = asyncio.ensure_future(send())
        try:
            while data := await reader.read(65536):
                queue.put_nowait((self._loop.time() + self.delay_s, data))
        except OSError:
            pass
        queue.put_nowait(None)
        await sender

    async def _client(self, reader, writer) -> None:  # type: ignore[no-untyped-def]
        import asyncio

        try:
            up_r, up_w = await asyncio.open_connection(*self.target)
        except OSError:
            writer.close()
            return
        await asyncio.gather(self._pipe(reader, up_w), self._pipe(up_r, writer), return_exceptions=True)

    def __enter__(self) -> DelayRelay:
        import asyncio

        self._thread.start()
        self._server = asyncio.run_coroutine_threadsafe(
            asyncio.start_server(self._client, *self.listen), self._loop
        ).result(timeout=5)
        return self

    def __exit__(self, *exc: object) -> None:
        async def stop() -> None:
            self._server.close()
            for task in [t for t in __import__("asyncio").all_tasks() if t is not __import__("asyncio").current_task()]:
                task.cancel()

        __import__("asyncio").run_coroutine_threadsafe(stop(), self._loop).result(timeout=5)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=5)
