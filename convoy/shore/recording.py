"""MCAP recordings of a fleet: the writer (a shore-station sink) and the reader (with recovery).

A recording holds, for every key of the fleet, one channel named by the key with the raw msgpack
payloads exactly as they came (message encoding ``msgpack``, no schema: the wire contract's schema
version is in the channel's metadata, ``convoy.wire.version``), ``log_time`` the receive time,
``publish_time`` the message's ``t`` and ``sequence`` its ``seq``. Liveliness tokens are channels
too (``convoy/<fleet>/alive/<rank>/<robot>``, metadata ``liveliness = true``), one msgpack
``{"alive": bool}`` per appearance and departure, so a replay can declare them again. Beside them
are the viewable channels of :mod:`convoy.shore.views` with Foxglove's schemas.

The file is chunked (``CHUNK_BYTES``) and indexed, and flushed after every chunk, so a recorder
killed mid-write loses at most the chunk it was filling: :func:`read_recording` then reads the
chunks that reached the disk (and says so). On close the writer adds the metadata record
``convoy.channels`` (per raw channel, JSON: messages, first and last ``seq``, missing ``seq`` numbers,
invalid payloads) and ``convoy.recording`` (fleet, start and end, counts).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import msgpack
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, Writer

from convoy.settings import ConfigError
from convoy.shore.views import View, ViewBuilder, ns
from convoy.wire import SCHEMA_VERSION, WireError, decode

CHUNK_BYTES = 128 * 1024  # ~0.15 s of a three-camera fleet: what a killed recorder can lose
MIN_FREE_BYTES = 64 * 1024 * 1024
PROFILE = "convoy"
MAGIC = b"\x89MCAP0\r\n"
HEADER_BYTES = len(MAGIC) + 9  # magic, then the header record's opcode and length


@dataclass
class ChannelCount:
    """What one raw channel received: messages, the ``seq`` range and the ``seq`` numbers missing in it."""

    messages: int = 0
    first_seq: int | None = None
    last_seq: int | None = None
    missing: int = 0
    out_of_order: int = 0
    invalid: int = 0

    def add(self, seq: int | None) -> None:
        self.messages += 1
        if seq is None:
            self.invalid += 1
            return
        if self.last_seq is None:
            self.first_seq = self.last_seq = seq
        elif seq > self.last_seq:
            self.missing += seq - self.last_seq - 1
            self.last_seq = seq
        else:
            self.out_of_order += 1

    def as_dict(self) -> dict:
        return asdict(self)


class McapSink:
    """Writes everything a :class:`~convoy.shore.station.ShoreStation` hears to an MCAP file.

    Opening checks the path at once: an unwritable path, a directory, or a disk with less than
    ``MIN_FREE_BYTES`` free (or that refuses the header) is a :class:`ConfigError` naming the file.
    """

    def __init__(self, path: Path, fleet: str, *, views: bool = True) -> None:
        self.path = Path(path)
        self.fleet = fleet
        self.views = ViewBuilder(fleet) if views else None
        self.counts: dict[str, ChannelCount] = {}
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._first: int | None = None
        self._last: int | None = None
        self._flushed_at = 0
        self.failed: str | None = None  # why a write failed (a full disk), once one has
        try:
            self._stream = open(self.path, "wb")  # closed in close()
        except OSError as exc:
            raise ConfigError(f"{self.path}: cannot write the recording: {exc.strerror}") from None
        try:
            if self.path.is_file():
                free = shutil.disk_usage(self.path.parent.resolve()).free
                if free < MIN_FREE_BYTES:
                    raise ConfigError(
                        f"{self.path}: only {free // 2**20} MiB free on its disk, "
                        f"a recording needs at least {MIN_FREE_BYTES // 2**20} MiB"
                    )
            self._writer = Writer(self._stream, chunk_size=CHUNK_BYTES, compression=CompressionType.LZ4)
            self._writer.start(profile=PROFILE, library=f"convoy (wire v{SCHEMA_VERSION})")
            self._stream.flush()
            os.fsync(self._stream.fileno())
        except OSError as exc:
            with contextlib.suppress(OSError):
                self._stream.close()
            raise ConfigError(f"{self.path}: cannot write the recording: {exc.strerror}") from None
        except ConfigError:
            self._stream.close()
            raise

    # -- the sink interface of ShoreStation -----------------------------------------------------

    def on_alive(self, key: str, alive: bool, log_time: int) -> None:
        cid = self._channel(key, {"liveliness": "true"})
        seq = self.counts[key].messages + 1  # appearances and departures, numbered here
        self.counts[key].add(seq)
        self._write(cid, log_time, msgpack.packb({"alive": alive}), log_time, seq)

    def on_sample(self, key: str, payload: bytes, log_time: int) -> None:
        try:
            msg = decode(payload)
            seq, publish = msg.seq, ns(msg.t)
            meta = {"convoy.wire.version": str(SCHEMA_VERSION), "kind": msg.KIND}
        except WireError:
            seq, publish, meta = None, log_time, {"convoy.wire.version": str(SCHEMA_VERSION)}
        cid = self._channel(key, meta)
        self.counts[key].add(seq)
        self._write(cid, log_time, payload, publish, seq or 0)
        if self.views is not None:
            for view in self.views.on_sample(key, payload, log_time):
                self._view(view)

    def on_chain(self, chain: list[str], log_time: int) -> None:
        if self.views is not None:
            for view in self.views.on_chain(chain, log_time):
                self._view(view)

    def close(self) -> None:
        """Finish the file: the summary, the index and the counts' metadata (after a failed write: just close)."""
        if self.failed is not None:
            with contextlib.suppress(OSError):
                self._stream.close()
            return
        channels = {k: json.dumps(c.as_dict()) for k, c in sorted(self.counts.items())}
        self._writer.add_metadata("convoy.channels", channels)
        self._writer.add_metadata(
            "convoy.recording",
            {
                "fleet": self.fleet,
                "wire_version": str(SCHEMA_VERSION),
                "start_ns": str(self._first or 0),
                "end_ns": str(self._last or 0),
                "messages": str(sum(c.messages for c in self.counts.values())),
                "missing": str(sum(c.missing for c in self.counts.values())),
            },
        )
        self._writer.finish()
        self._stream.close()

    # -- internals ------------------------------------------------------------------------------

    def _channel(self, key: str, metadata: dict[str, str]) -> int:
        cid = self._channels.get(key)
        if cid is None:
            cid = self._channels[key] = self._writer.register_channel(key, "msgpack", 0, metadata)
            self.counts[key] = ChannelCount()
        return cid

    def _view(self, view: View) -> None:
        cid = self._channels.get(view.topic)
        if cid is None:
            sid = self._schemas.get(view.schema.name)
            if sid is None:
                sid = self._schemas[view.schema.name] = self._writer.register_schema(
                    view.schema.name, view.schema.encoding, view.schema.data
                )
            cid = self._channels[view.topic] = self._writer.register_channel(view.topic, "protobuf", sid, {})
        self._write(cid, view.log_time, view.data, view.publish_time, 0)

    def _write(self, cid: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        self._first = log_time if self._first is None else min(self._first, log_time)
        self._last = log_time if self._last is None else max(self._last, log_time)
        try:
            self._writer.add_message(cid, log_time=log_time, data=data, publish_time=publish_time, sequence=sequence)
            if (at := self._stream.tell()) != self._flushed_at:  # a chunk went out: get it to the disk now
                self._flushed_at = at
                self._stream.flush()
        except OSError as exc:
            self.failed = f"{self.path}: writing the recording failed: {exc.strerror}"
            raise


RawMessage = tuple[str, dict[str, str], int, int, bytes]
"""``(topic, channel metadata, log_time ns, sequence, data)`` of a raw channel's message."""


@dataclass
class Recording:
    """A recording opened for reading: what it holds (one scan at open) and its raw messages, streamed.

    Iterating a recording reads the file again, chunk by chunk: a complete file in log-time order, a
    recovered one in the order it was written, up to its last whole chunk. Memory stays bounded by a
    chunk, whatever the length of the dive.
    """

    path: Path
    complete: bool  # False: the file had no summary (a killed recorder); what reached the disk is read
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    views: dict[str, int] = field(default_factory=dict)  # viewable topic → messages
    raw: int = 0  # raw messages
    first_ns: int = 0
    last_ns: int = 0
    _counts: dict[str, ChannelCount] = field(default_factory=dict)

    def __iter__(self) -> Iterator[RawMessage]:
        with open(self.path, "rb") as f:
            for _schema, channel, message in _messages(f, self.complete, self.path):
                if channel.message_encoding == "msgpack":
                    yield channel.topic, dict(channel.metadata), message.log_time, message.sequence, bytes(message.data)

    @property
    def messages(self) -> list[RawMessage]:
        """Every raw message in a list (for small files and tests; iterate the recording otherwise)."""
        return list(self)

    @property
    def seconds(self) -> float:
        return (self.last_ns - self.first_ns) / 1e9 if self.raw else 0.0

    def counts(self) -> dict[str, dict]:
        """Per raw channel, the counts of the file's metadata, or counted from the messages if it has none."""
        if "convoy.channels" in self.metadata:
            return {k: json.loads(v) for k, v in self.metadata["convoy.channels"].items()}
        return {k: c.as_dict() for k, c in sorted(self._counts.items())}

    def describe(self) -> str:
        """One line: how much the file holds and whether it was recovered."""
        how = "complete" if self.complete else "recovered from a file without summary (recorder killed?)"
        return f"{self.path}: {self.seconds:.1f} s, {self.raw} messages on {len(self.counts())} channels, {how}"


def read_recording(path: Path) -> Recording:
    """Open a recording (one scan: counts, times); a file that is not MCAP, or cut inside its header, is a ConfigError.

    A file without summary (a recorder killed mid-write) is read linearly up to the last record that
    reached the disk whole.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(HEADER_BYTES)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    if not head.startswith(MAGIC[: len(head)]) or len(head) < len(MAGIC):
        raise ConfigError(f"{path}: not an MCAP file (it does not start with the MCAP magic)")
    if len(head) < HEADER_BYTES:
        raise ConfigError(f"{path}: an MCAP file cut inside its header ({len(head)} bytes)")
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except Exception:  # a truncated file has no footer: mcap raises many types on what it finds there
            summary = None
        rec = Recording(path, complete=summary is not None and bool(summary.chunk_indexes))
        f.seek(0)
        for _schema, channel, message in _messages(f, rec.complete, path):
            if channel.message_encoding != "msgpack":
                rec.views[channel.topic] = rec.views.get(channel.topic, 0) + 1
                continue
            rec._counts.setdefault(channel.topic, ChannelCount()).add(message.sequence)
            rec.first_ns = message.log_time if not rec.raw else min(rec.first_ns, message.log_time)
            rec.last_ns = max(rec.last_ns, message.log_time)
            rec.raw += 1
        if rec.complete:
            f.seek(0)
            rec.metadata = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    if not rec.raw and not rec.complete:
        raise ConfigError(f"{path}: an MCAP file with no complete chunk (nothing could be recovered)")
    return rec


def _messages(f, complete: bool, path: Path) -> Iterator:
    """``(schema, channel, message)``: a complete file's in log-time order; a cut file's as written, to the cut."""
    try:
        if complete:
            yield from make_reader(f).iter_messages(log_time_order=True)
        else:
            yield from NonSeekingReader(f).iter_messages(log_time_order=False)
    except Exception as exc:  # a killed recorder's file ends in a record cut anywhere: mcap raises many types
        if complete:
            detail = str(exc) if isinstance(exc, (McapError, EOFError, ValueError, OSError)) else type(exc).__name__
            raise ConfigError(f"{path}: a damaged MCAP file: {detail}") from None
