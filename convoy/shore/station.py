"""The shore station's Zenoh side: subscriptions feeding a :class:`FleetMonitor`, and the dashboard.

With *sinks* (a recording, the live Foxglove view) the station subscribes to every key of the fleet
(``convoy/<fleet>/**``) instead of states and telemetry only, stamps each sample with its receive
time as it arrives, and hands every sample, every liveliness change and every change of the chain
to each sink, from the same drain that feeds the monitor and the demo's summary: what a recording
holds is exactly what the station saw.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Sequence
from typing import Any, Protocol

from convoy.shore.monitor import FleetMonitor
from convoy.shore.recorder import ConvoyRecorder
from convoy.transport import NetworkOptions, open_session
from convoy.transport.history import MissCounter, recovering_subscriber, source_of
from convoy.transport.inbox import PayloadInbox
from convoy.wire import WireError, WorldTruth, decode, keys

ALL_QUEUE = 16384  # with sinks: every sample of the fleet (camera frames included) waiting for poll()
STATE_QUEUE = 4096  # states (key, payload copies) waiting for poll(); a flood or key spray drops the oldest
FIRST_FRAME_WAIT_S = 1.5  # the dashboard waits at most this long for the fleet before its first frame


class Sink(Protocol):
    """Where a station with sinks sends what it hears (times: receive time, ns since the epoch)."""

    def on_alive(self, key: str, alive: bool, log_time: int) -> None: ...
    def on_sample(self, key: str, payload: bytes, log_time: int) -> None: ...
    def on_chain(self, chain: list[str], log_time: int) -> None: ...
    def close(self) -> None: ...


class SourcedInbox(PayloadInbox):
    """A :class:`PayloadInbox` of ``(key, payload, source)``: the publisher it came from, for misses."""

    def _item(self, sample: Any) -> tuple[str, bytes, str | None]:
        return (*super()._item(sample), source_of(sample))


class StampedInbox(PayloadInbox):
    """A :class:`PayloadInbox` of ``(key, payload, receive time ns, source)``: stamped on arrival, in the
    Zenoh callback."""

    def _item(self, sample: Any) -> tuple[str, bytes, int, str | None]:
        return (*super()._item(sample), time.time_ns(), source_of(sample))


class ShoreStation:
    """Opens a session, listens to liveliness, states and telemetry of one fleet. A context manager."""

    def __init__(
        self, opts: NetworkOptions, recorder: ConvoyRecorder | None = None, sinks: Sequence[Sink] = ()
    ) -> None:
        """``recorder``: also keep every telemetry message and the world's ``sim/truth`` (demo summary).
        ``sinks``: also hear every key of the fleet and give each sample to each sink (closed on exit)."""
        self.opts = opts
        self.sinks = list(sinks)
        self._chain: list[str] | None = None
        self.monitor = FleetMonitor(opts.fleet, debounce_s=opts.debounce_s)
        self.recorder = recorder
        self._truth: Any = None
        self._misses = MissCounter()
        self._session: Any = None
        self._entities: list[Any] = []

    def __enter__(self) -> ShoreStation:
        try:
            return self._open()
        except BaseException:
            for sink in self.sinks:
                sink.close()
            raise

    def _open(self) -> ShoreStation:
        import zenoh

        fleet = self.opts.fleet
        self._session = open_session(self.opts).__enter__()
        s = self._session
        self._alive = s.liveliness().declare_subscriber(
            keys.alive_all(fleet), zenoh.handlers.FifoChannel(4096), history=True
        )
        # States and telemetry through recovering subscribers: after an outage the robots' caches
        # fill the gap, and what they no longer hold is reported as missed (convoy.transport.history).
        if self.sinks:
            self._all_box = StampedInbox(ALL_QUEUE)
            everything = recovering_subscriber(s, keys.everything(fleet), self._all_box)
            self._entities = [self._alive, everything, everything.sample_miss_listener(self._misses.on_miss)]
            return self
        self._state_box = SourcedInbox(STATE_QUEUE)
        self._tele_box = SourcedInbox(65536 if self.recorder else 256)
        self._states = recovering_subscriber(s, keys.all_robots(fleet, "state"), self._state_box)
        self._tele = recovering_subscriber(s, keys.all_robots(fleet, "telemetry"), self._tele_box)
        self._entities = [
            self._alive,
            self._states.sample_miss_listener(self._misses.on_miss),
            self._tele.sample_miss_listener(self._misses.on_miss),
            self._states,
            self._tele,
        ]
        if self.recorder is not None:
            self._truth = s.declare_subscriber(keys.truth(fleet), zenoh.handlers.FifoChannel(65536))
            self._entities.append(self._truth)
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            for e in self._entities:
                e.undeclare()
            self._session.__exit__(*exc)
        finally:
            for sink in self.sinks:
                sink.close()

    @property
    def dropped(self) -> int:
        """Samples pushed out of the full queue of a station with sinks before poll() read them."""
        return self._all_box.dropped if self.sinks else 0

    def poll(self) -> None:
        """Move everything received so far into the monitor (call from the main loop)."""
        import zenoh

        now = time.monotonic()
        while (sample := self._alive.try_recv()) is not None:
            self.hear_alive(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, now, time.time_ns())
        if self.sinks:
            self._poll_all(now)
            return
        for box in (self._state_box, self._tele_box):
            while (item := box.try_recv()) is not None:
                try:
                    self._on_robot_sample(item[0], item[1], now, item[2])
                except Exception:
                    self.monitor.on_error("robot")
        self._drain_misses()
        if self._truth is not None:
            while (sample := self._truth.try_recv()) is not None:
                try:
                    self._on_truth(sample.payload.to_bytes())
                except Exception:
                    self.monitor.on_error("truth")

    def _poll_all(self, now: float) -> None:
        while (item := self._all_box.try_recv()) is not None:
            self.hear(item[0], item[1], now, item[2])
            if item[3] is not None and (parsed := keys.parse_robot_topic(self.opts.fleet, item[0])) is not None:
                self._misses.seen(item[3], parsed)
        self._drain_misses()
        self.hear_chain(time.time_ns())

    def _drain_misses(self) -> None:
        for label, count in self._misses.drain():
            if label is None:
                self.monitor.missed_unattributed += count
            else:
                self.monitor.on_missed(label[0], label[1], count)

    def hear_alive(self, key: str, alive: bool, now: float, log_time: int) -> None:
        """A liveliness token of the fleet appeared or went (``now``: the monitor's clock; ``log_time``: ns)."""
        try:
            parsed = keys.parse_alive(self.opts.fleet, key)
            if parsed:
                self.monitor.on_alive(parsed[0], parsed[1], alive, key, now)
        except Exception:  # one odd sample must not stop the shore
            self.monitor.on_error("alive")
            return
        if parsed:
            for sink in self.sinks:  # a sink's failure (a full disk) is the caller's to report: not caught
                sink.on_alive(key, alive, log_time)

    def hear(self, key: str, payload: bytes, now: float, log_time: int) -> None:
        """One sample on any key of the fleet: to the monitor, the summary's recorder and every sink.

        :func:`convoy.shore.report.report` feeds a recording through here, so a report sees a
        recorded run exactly as the station that recorded it did.
        """
        try:
            if key == keys.truth(self.opts.fleet):
                if self.recorder is not None:
                    self._on_truth(payload)
            elif (parsed := keys.parse_robot_topic(self.opts.fleet, key)) is None or parsed[1] in (
                "state",
                "telemetry",
            ):
                self._on_robot_sample(key, payload, now)
        except Exception:
            self.monitor.on_error("robot")
        for sink in self.sinks:  # a sink's failure (a full disk) is the caller's to report: not caught
            sink.on_sample(key, payload, log_time)

    def hear_chain(self, log_time: int) -> None:
        """Tell the sinks the chain when it changed."""
        chain = self.monitor.chain()
        if chain != self._chain:
            self._chain = chain
            for sink in self.sinks:
                sink.on_chain(chain, log_time)

    def _on_truth(self, payload: bytes) -> None:
        try:
            self.recorder.on_truth(decode(payload, expect=WorldTruth))
        except WireError:
            self.monitor.invalid_unattributed += 1

    def _on_robot_sample(self, key: str, payload: bytes, now: float, source: str | None = None) -> None:
        parsed = keys.parse_robot_topic(self.opts.fleet, key)
        if parsed is None:
            self.monitor.invalid_unattributed += 1
            return
        self._misses.seen(source, parsed)
        self.monitor.on_sample(parsed[0], parsed[1], payload, now)
        view = self.monitor.robots.get(parsed[0])
        if self.recorder is not None and parsed[1] == "telemetry" and view is not None:
            tel = view.telemetry
            if tel is not None and tel.sender == parsed[0]:
                self.recorder.on_telemetry(tel)

    def settle(self, timeout: float = FIRST_FRAME_WAIT_S) -> None:
        """Poll until every robot whose token has arrived has reported its state (so a first frame
        shows the chain, not ``chain: []``), or ``timeout``; returns early, after 0.5 s, on an empty fleet."""
        t0 = time.monotonic()
        while (elapsed := time.monotonic() - t0) < timeout:
            self.poll()
            alive = self.monitor.alive_robots()
            if alive and all(v.mode is not None for v in alive):
                return
            if not alive and elapsed >= 0.5:
                return
            time.sleep(0.02)

    def dashboard(self, refresh: float, fmt: str = "table") -> int:
        """Live terminal table until SIGINT/SIGTERM (``fmt=json``: one JSON line per refresh)."""
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        self.settle()
        if fmt == "json":
            while not stop.is_set():
                self.poll()
                print(json.dumps(self.monitor.snapshot(time.monotonic())), flush=True)
                stop.wait(refresh)
            return 0
        from rich.live import Live

        with Live(self.render(), refresh_per_second=max(1, int(1 / refresh)), screen=False) as live:
            while not stop.is_set():
                self.poll()
                live.update(self.render())
                stop.wait(refresh)
        return 0

    def render(self) -> Any:
        from rich import box
        from rich.table import Table

        snap = self.monitor.snapshot(time.monotonic())
        table = Table(
            box=box.SIMPLE_HEAD,
            pad_edge=False,
            collapse_padding=True,
            title=f"convoy fleet {snap['fleet']} — chain: {' ← '.join(snap['chain']) or '(none)'}",
        )
        for col in ("robot", "rank", "ahead", "mode", "model", "age s", "Hz", "bad", "box/stale"):
            table.add_column(col, justify="right" if col in ("rank", "age s", "Hz", "bad") else "left", no_wrap=True)
        for r in snap["robots"]:
            view = self.monitor.robots[r["id"]]
            tel = view.telemetry
            target = "-"
            if tel is not None and tel.track is not None:
                target = f"{tel.track.box.w:.2f}×{tel.track.box.h:.2f}/{tel.track.stale_s:.1f}s"
            age = "-" if r["age_s"] is None else f"{r['age_s']:.2f}"
            health = view.state.health if view.state is not None else {}
            perception = (
                "failed" if health.get("perception_failed") else "ready" if health.get("perception_ready") else "off"
            )
            style = "red" if r["age_s"] is None or r["age_s"] > 1.0 else None
            table.add_row(
                r["id"],
                str(r["rank"]),
                r["predecessor"] or "-",
                r["mode"] or "-",
                perception,
                age,
                f"{r['rate_hz']:.1f}",
                str(r["invalid"] + r["invalid_rx"]),
                target,
                style=style,
            )
        return table
