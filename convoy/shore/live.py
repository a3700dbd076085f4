"""The live view: the viewable channels of :mod:`convoy.shore.views`, served over Foxglove's WebSocket protocol.

A :class:`FoxgloveSink` is a shore-station sink that starts the Foxglove SDK's WebSocket server on
127.0.0.1 (``port=0``: any free port, read back from :attr:`FoxgloveSink.port`) and logs each view
on a channel with the view's Foxglove schema, advertised on first use. Open
``ws://127.0.0.1:<port>`` in the Foxglove app ("Open connection" → Foxglove WebSocket).
"""

from __future__ import annotations

from typing import Any

from convoy.settings import ConfigError
from convoy.shore.views import View, ViewBuilder

HOST = "127.0.0.1"
DEFAULT_PORT = 8765


class FoxgloveSink:
    """Serves a fleet's viewable channels live; ``close()`` stops the server."""

    def __init__(self, fleet: str, port: int = DEFAULT_PORT, host: str = HOST) -> None:
        import foxglove

        self._foxglove = foxglove
        self.views = ViewBuilder(fleet)
        self._channels: dict[str, Any] = {}
        try:
            self._server = foxglove.start_server(name=f"convoy {fleet}", host=host, port=port)
        except Exception as exc:  # the SDK raises its own error types for a port in use
            raise ConfigError(f"--port {port}: the Foxglove server cannot listen on {host}:{port}: {exc}") from None
        self.port = self._server.port

    def on_alive(self, key: str, alive: bool, log_time: int) -> None:
        pass  # the chain log says who is in the convoy

    def on_sample(self, key: str, payload: bytes, log_time: int) -> None:
        for view in self.views.on_sample(key, payload, log_time):
            self._log(view)

    def on_chain(self, chain: list[str], log_time: int) -> None:
        for view in self.views.on_chain(chain, log_time):
            self._log(view)

    def close(self) -> None:
        for channel in self._channels.values():
            channel.close()
        self._server.stop()

    def _log(self, view: View) -> None:
        channel = self._channels.get(view.topic)
        if channel is None:
            channel = self._channels[view.topic] = self._foxglove.Channel(
                view.topic, message_encoding="protobuf", schema=view.schema
            )
        channel.log(view.data, log_time=view.log_time)
