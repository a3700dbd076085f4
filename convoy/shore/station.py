"""The shore station's Zenoh side: subscriptions feeding a :class:`FleetMonitor`, and the dashboard."""

from __future__ import annotations

import json
import signal
import threading
import time
from typing import Any

from convoy.shore.monitor import FleetMonitor
from convoy.shore.recorder import ConvoyRecorder
from convoy.transport import NetworkOptions, open_session
from convoy.wire import WireError, WorldTruth, decode, keys


class ShoreStation:
    """Opens a session, listens to liveliness, states and telemetry of one fleet. A context manager."""

    def __init__(self, opts: NetworkOptions, recorder: ConvoyRecorder | None = None) -> None:
        """``recorder``: also keep every telemetry message and the world's ``sim/truth`` (demo summary)."""
        self.opts = opts
        self.monitor = FleetMonitor(opts.fleet)
        self.recorder = recorder
        self._truth: Any = None
        self._session: Any = None
        self._entities: list[Any] = []

    def __enter__(self) -> ShoreStation:
        import zenoh

        fleet = self.opts.fleet
        self._session = open_session(self.opts).__enter__()
        s = self._session
        self._alive = s.liveliness().declare_subscriber(keys.alive_all(fleet), zenoh.handlers.FifoChannel(4096), history=True)
        self._states = s.declare_subscriber(keys.all_robots(fleet, "state"), zenoh.handlers.FifoChannel(65536))
        tele_handler = zenoh.handlers.FifoChannel(65536) if self.recorder else zenoh.handlers.RingChannel(256)
        self._tele = s.declare_subscriber(keys.all_robots(fleet, "telemetry"), tele_handler)
        self._entities = [self._alive, self._states, self._tele]
        if self.recorder is not None:
            self._truth = s.declare_subscriber(keys.truth(fleet), zenoh.handlers.FifoChannel(65536))
            self._entities.append(self._truth)
        return self

    def __exit__(self, *exc: object) -> None:
        for e in self._entities:
            e.undeclare()
        self._session.__exit__(*exc)

    def poll(self) -> None:
        """Move everything received so far into the monitor (call from the main loop)."""
        import zenoh

        now = time.monotonic()
        while (sample := self._alive.try_recv()) is not None:
            parsed = keys.parse_alive(self.opts.fleet, str(sample.key_expr))
            if parsed:
                self.monitor.on_alive(parsed[0], parsed[1], sample.kind == zenoh.SampleKind.PUT)
        for sub in (self._states, self._tele):
            while (sample := sub.try_recv()) is not None:
                parsed = keys.parse_robot_topic(self.opts.fleet, str(sample.key_expr))
                if parsed is None:
                    self.monitor.invalid_unattributed += 1
                    continue
                self.monitor.on_sample(parsed[0], parsed[1], sample.payload.to_bytes(), now)
                if self.recorder is not None and parsed[1] == "telemetry":
                    tel = self.monitor.robots[parsed[0]].telemetry
                    if tel is not None and tel.sender == parsed[0]:
                        self.recorder.on_telemetry(tel)
        if self._truth is not None:
            while (sample := self._truth.try_recv()) is not None:
                try:
                    self.recorder.on_truth(decode(sample.payload.to_bytes(), expect=WorldTruth))
                except WireError:
                    self.monitor.invalid_unattributed += 1

    def dashboard(self, refresh: float, fmt: str = "table") -> int:
        """Live terminal table until SIGINT/SIGTERM (``fmt=json``: one JSON line per refresh)."""
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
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
        table = Table(box=box.SIMPLE_HEAD, pad_edge=False, collapse_padding=True, title=f"convoy fleet {snap['fleet']} — chain: {' ← '.join(snap['chain']) or '(none)'}")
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
            perception = ("failed" if health.get("perception_failed") else
                          "ready" if health.get("perception_ready") else "off")
            style = "red" if r["age_s"] is None or r["age_s"] > 1.0 else None
            table.add_row(r["id"], str(r["rank"]), r["predecessor"] or "-", r["mode"] or "-", perception, age,
                          f"{r['rate_hz']:.1f}", str(r["invalid"] + r["invalid_rx"]), target, style=style)
        return table
