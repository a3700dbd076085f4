"""Replay: a recording's raw messages put back onto Zenoh, in log-time order, at the recorded pace.

Every raw channel's payloads go out unchanged on their key (the fleet renamed with ``fleet``), the
liveliness tokens are declared and undeclared again when they appeared and went, so
``convoy shore``, a second recorder or any subscriber sees the run again. The viewable channels are
not replayed (they are derived from the raw ones; a recorder of the replay makes them again).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

import msgpack

from convoy.shore.recording import Recording
from convoy.transport import NetworkOptions, open_session
from convoy.wire import keys

ROOT = keys.ROOT + "/"
PEER_WAIT_S = 3.0  # at most this long for a first peer or router before the first message goes out
DECLARE_WAIT_S = 0.5


@dataclass
class ReplayResult:
    messages: int = 0
    tokens: int = 0
    loops: int = 0
    seconds: float = 0.0


def rename(key: str, fleet: str | None) -> str:
    """``convoy/<old>/rest`` as ``convoy/<fleet>/rest`` (unchanged when ``fleet`` is None)."""
    if fleet is None or not key.startswith(ROOT):
        return key
    rest = key[len(ROOT) :].partition("/")[2]
    return f"{keys.fleet_prefix(fleet)}/{rest}"


def replay(
    rec: Recording,
    opts: NetworkOptions,
    *,
    rename_to: str | None = None,
    rate: float = 1.0,
    loop: bool = False,
    stop: threading.Event | None = None,
    clock: Any = time.monotonic,
) -> ReplayResult:
    """Put ``rec``'s raw messages on Zenoh ``rate`` times as fast as recorded, once or until ``stop``."""
    stop = stop or threading.Event()
    result = ReplayResult()
    t_start = clock()
    with open_session(opts) as session:
        _await_peer(session, stop)
        publishers: dict[str, Any] = {}
        tokens: dict[str, Any] = {}
        try:
            while not stop.is_set():
                t0, first = clock(), rec.first_ns
                for topic, meta, log_time, _seq, data in rec:  # streamed from the file, chunk by chunk
                    wait = (log_time - first) / 1e9 / rate - (clock() - t0)
                    if wait > 0 and stop.wait(wait):
                        break
                    key = rename(topic, rename_to)
                    if meta.get("liveliness") == "true":
                        alive = msgpack.unpackb(data).get("alive") is True
                        if alive and key not in tokens:
                            tokens[key] = session.liveliness().declare_token(key)
                            result.tokens += 1
                        elif not alive and key in tokens:
                            tokens.pop(key).undeclare()
                        continue
                    pub = publishers.get(key)
                    if pub is None:
                        pub = publishers[key] = session.declare_publisher(key)
                    pub.put(data)
                    result.messages += 1
                result.loops += 1
                if not loop:
                    break
                for token in tokens.values():  # a new loop: the run starts again with nobody alive
                    token.undeclare()
                tokens.clear()
        finally:
            for e in (*tokens.values(), *publishers.values()):
                e.undeclare()
    result.seconds = round(clock() - t_start, 3)
    return result


def _await_peer(session: Any, stop: threading.Event, timeout: float = PEER_WAIT_S) -> None:
    """Wait until the session has linked to a peer or router (what is put before that reaches nobody),
    then as long again for the subscribers' declarations to arrive."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and not stop.is_set():
        if list(session.info.peers_zid()) or list(session.info.routers_zid()):
            stop.wait(DECLARE_WAIT_S)
            return
        stop.wait(0.02)
