"""Bus recordings as MCAP files (https://mcap.dev), written and read with the ``mcap`` library.

One channel per key-expression (the topic is the full key ``humanav/<robot>/<topic>``); a message is
the sample's payload exactly as it travelled (message encoding ``msgpack``), its log time the recorder's
receive time, its publish time the message's own ``stamp_s``, its sequence a per-channel counter of the
recorder (a sample dropped by the recorder leaves a gap). A channel's schema is its model's pydantic
JSON Schema (schema encoding ``jsonschema``, :mod:`shared.bus.catalog`); the channel metadata names the
model. File metadata records ``humanav`` (robot, keys, git revision, start) and ``settings``.

:class:`RecordingWriter` closes a chunk at least every ``chunk_s`` and writes each chunk straight to the
file (no user-space buffer), so a killed recorder leaves every chunk but the one in progress.
:func:`read_recording` streams any recording, complete or cut short (it stops at the last whole record;
``Recording.complete`` says which), :func:`recover` rewrites a cut file as a complete one, and
:func:`export_json` writes a copy with JSON messages (message encoding ``json``) that Foxglove and any MCAP
reader decode field by field.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack

from shared.bus.catalog import ANY_OBJECT_SCHEMA, json_schema_bytes, model_for_key, schema_name

MSGPACK = "msgpack"
JSON = "json"
JSONSCHEMA = "jsonschema"
PROFILE = ""  # no ROS profile
LIBRARY = "humanav"
MAGIC = b"\x89MCAP0\r\n"


class RecordingError(ValueError):
    """A recording cannot be read or written (not MCAP, unknown compression …)."""


class _DirectStream:
    """A write-only file stream without a user-space buffer: what the MCAP writer hands it reaches the OS
    at once (a kill -9 loses nothing written)."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time


def _fast_writer_class() -> Any:
    """The ``mcap`` library's Writer with a batch ``add_messages``: the same records, indexes and statistics
    as ``add_message`` one by one (a test checks the files are byte-identical), in a few µs per message
    instead of ~15 (the per-field method calls of the generic path). It reaches into the Writer's private
    state; if a future ``mcap`` lays that out differently, ``add_messages`` falls back to ``add_message``."""
    from mcap.records import MessageIndex
    from mcap.writer import Writer

    class FastWriter(Writer):
        def add_messages(self, items: list[tuple[int, int, bytes, int, int]]) -> None:
            try:
                cb = self._Writer__chunk_builder  # type: ignore[attr-defined]
                st = self._Writer__statistics  # type: ignore[attr-defined]
                limit = self._Writer__chunk_size  # type: ignore[attr-defined]
                finalize = self._Writer__maybe_finalize_chunk  # type: ignore[attr-defined]
                buf = cb.record_writer._buffer
                counts = st.channel_message_counts
            except AttributeError:
                for cid, log, data, pub, seq in items:
                    self.add_message(cid, log_time=log, data=data, publish_time=pub, sequence=seq)
                return
            pack = _MESSAGE_HEAD.pack
            for cid, log, data, pub, seq in items:
                if st.message_count == 0:
                    st.message_start_time = log
                elif log < st.message_start_time:
                    st.message_start_time = log
                if log > st.message_end_time:
                    st.message_end_time = log
                counts[cid] += 1
                st.message_count += 1
                if cb.num_messages == 0:
                    cb.message_start_time = log
                elif log < cb.message_start_time:
                    cb.message_start_time = log
                if log > cb.message_end_time:
                    cb.message_end_time = log
                mi = cb.message_indices.get(cid)
                if not mi:
                    mi = cb.message_indices[cid] = MessageIndex(channel_id=cid, records=[])
                mi.records.append((log, buf.tell()))
                cb.num_messages += 1
                buf.write(pack(5, 22 + len(data), cid, seq, log, pub))
                buf.write(data)
                if buf.tell() > limit:
                    finalize()
                    buf = cb.record_writer._buffer  # a new buffer after the chunk

    return FastWriter


def _compression(name: str) -> Any:
    from mcap.writer import CompressionType

    try:
        return {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[name]
    except KeyError:
        raise RecordingError(f"unknown compression {name!r} (zstd, lz4 or none)") from None


def redact(data: Any) -> Any:
    """Settings as a dict with every password and token replaced by ``***``."""
    if isinstance(data, dict):
        return {k: ("***" if k in ("password", "token") and v else redact(v)) for k, v in data.items()}
    if isinstance(data, list):
        return [redact(v) for v in data]
    return data


def settings_metadata(settings: Any) -> dict[str, str]:
    """``settings`` metadata record: one JSON string per section (secrets redacted)."""
    dump = redact(settings.model_dump(mode="json"))
    return {k: json.dumps(v, sort_keys=True) for k, v in dump.items()}


class RecordingWriter:
    """An MCAP file being written: channels (with their schemas) registered on first use."""

    def __init__(self, path: str | Path, *, compression: str = "zstd", chunk_bytes: int = 1_000_000,
                 message_encoding: str = MSGPACK, metadata: Mapping[str, Mapping[str, str]] | None = None) -> None:  # fmt: skip
        self.path = Path(path)
        self.message_encoding = message_encoding
        self._stream = _DirectStream(self.path)
        self._writer = _fast_writer_class()(self._stream, chunk_size=chunk_bytes, compression=_compression(compression))
        self._writer.start(profile=PROFILE, library=LIBRARY)
        for name, data in (metadata or {}).items():
            self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self.messages = 0
        self.closed = False

    @property
    def bytes_written(self) -> int:
        return self._stream.tell()

    def channel(self, key: str, source: Channel | None = None) -> int:
        """The channel id of ``key``: registered on first use with the schema of ``source`` (a channel of
        another recording, copied as it was) or of the key's model."""
        cid = self._channels.get(key)
        if cid is not None:
            return cid
        model = model_for_key(key)
        if source is not None and source.schema_encoding:
            sid = self._schemas.get(source.schema_name)
            if sid is None:
                sid = self._schemas[source.schema_name] = self._writer.register_schema(
                    source.schema_name, source.schema_encoding, source.schema)
            meta = dict(source.metadata)
        elif model is not None:
            name = schema_name(model)
            sid = self._schemas.get(name)
            if sid is None:
                sid = self._schemas[name] = self._writer.register_schema(name, JSONSCHEMA, json_schema_bytes(model))
            meta = {"model": model.__name__, "schema_version": str(model.SCHEMA)}
        else:  # a key no humanav process publishes: any object
            sid = self._schemas.get("")
            if sid is None:
                sid = self._schemas[""] = self._writer.register_schema(
                    "humanav.Any", JSONSCHEMA, json.dumps(ANY_OBJECT_SCHEMA).encode())
            meta = {"model": ""}
        cid = self._channels[key] = self._writer.register_channel(key, self.message_encoding, sid, meta)
        return cid

    def write(self, key: str, data: bytes, log_ns: int, publish_ns: int, sequence: int,
              source: Channel | None = None) -> None:
        self._writer.add_message(self.channel(key, source), log_time=log_ns, data=data, publish_time=publish_ns,
                                 sequence=sequence & 0xFFFFFFFF)  # fmt: skip
        self.messages += 1

    def write_batch(self, items: list[tuple[str, bytes, int, int, int]]) -> None:
        """Many ``(key, data, log_ns, publish_ns, sequence)`` at once (the recorder's fast path)."""
        chans = self._channels
        rows: list[tuple[int, int, bytes, int, int]] = []
        for key, data, log_ns, pub_ns, seq in items:
            cid = chans.get(key)
            if cid is None:  # a new channel's records go where its first message goes, as with write()
                self._writer.add_messages(rows)
                rows = []
                cid = self.channel(key)
            rows.append((cid, log_ns, data, pub_ns, seq & 0xFFFFFFFF))
        self._writer.add_messages(rows)
        self.messages += len(items)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the OS."""
        self._writer.flush()

    def close(self) -> None:
        """Write the summary (indexes, statistics) and the footer; fsync."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
            self._stream.fsync()
        finally:
            self._stream.close()


# ---------------------------------------------------------------------- reading
@dataclass(frozen=True)
class Channel:
    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema: bytes
    metadata: dict[str, str]


@dataclass(frozen=True)
class RecordedMessage:
    channel: Channel
    log_ns: int
    publish_ns: int
    sequence: int
    data: bytes

    @property
    def key(self) -> str:
        return self.channel.topic


@dataclass
class Recording:
    """What :func:`read_recording` found, filled while its messages are iterated."""

    path: Path
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False  # the footer was reached (False: cut short, e.g. a killed recorder)
    messages: int = 0
    error: str | None = None  # why reading stopped early


def is_complete(path: str | Path) -> bool:
    """The file ends with the MCAP magic (its footer was written)."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() < 2 * len(MAGIC):
                return False
            f.seek(-len(MAGIC), os.SEEK_END)
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def read_recording(path: str | Path, info: Recording | None = None) -> Iterator[RecordedMessage]:
    """Every message of a recording in file order (= receive order), complete or cut short: reading stops
    quietly at the first incomplete or corrupt record (``info.complete`` False, ``info.error`` why)."""
    from mcap.exceptions import McapError
    from mcap.records import Channel as McapChannel
    from mcap.records import Footer, Metadata, Schema
    from mcap.records import Message as McapMessage
    from mcap.stream_reader import StreamReader

    info = info if info is not None else Recording(Path(path))
    schemas: dict[int, Any] = {}
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            if MAGIC.startswith(head):  # empty or cut within the magic: a file just opened, nothing in it yet
                info.error = "no data yet" if not head else "cut within the file's magic"
                return
            raise RecordingError(f"{path}: not an MCAP file (it starts with {head[:8]!r})")
        f.seek(0)
        records = StreamReader(f, validate_crcs=True).records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                return
            except (McapError, EOFError, ValueError, OSError, Exception) as exc:  # noqa: BLE001 - a cut or damaged tail
                info.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                return
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, McapChannel):
                s = schemas.get(rec.schema_id)
                info.channels[rec.id] = Channel(rec.id, rec.topic, rec.message_encoding, s.name if s else "",
                                                s.encoding if s else "", bytes(s.data) if s else b"",
                                                dict(rec.metadata))  # fmt: skip
            elif isinstance(rec, McapMessage):
                ch = info.channels.get(rec.channel_id)
                if ch is None:
                    continue
                info.messages += 1
                yield RecordedMessage(ch, int(rec.log_time), int(rec.publish_time), int(rec.sequence), bytes(rec.data))
            elif isinstance(rec, Metadata):
                info.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Footer):
                info.complete = True


def load_recording(path: str | Path) -> tuple[Recording, list[RecordedMessage]]:
    info = Recording(Path(path))
    msgs = list(read_recording(path, info))
    return info, msgs


def summarise(path: str | Path) -> dict[str, Any]:
    """Channels with their message counts, time span, completeness and metadata (``humanav record info``)."""
    info = Recording(Path(path))
    counts: dict[str, int] = {}
    first = last = None
    for m in read_recording(path, info):
        counts[m.key] = counts.get(m.key, 0) + 1
        first = m.log_ns if first is None else min(first, m.log_ns)
        last = m.log_ns if last is None else max(last, m.log_ns)
    chans = {c.topic: c for c in info.channels.values()}
    return {
        "path": str(path), "complete": info.complete, "error": info.error, "messages": info.messages,
        "start_s": first / 1e9 if first is not None else None, "end_s": last / 1e9 if last is not None else None,
        "duration_s": (last - first) / 1e9 if first is not None and last is not None else 0.0,
        "channels": {k: {"messages": n, "message_encoding": chans[k].message_encoding, "schema": chans[k].schema_name}
                     for k, n in sorted(counts.items())},
        "metadata": info.metadata,
    }  # fmt: skip


def _copy(src: Path, out_path: Path, *, message_encoding: str, compression: str, convert: Any = None,
          extra: Mapping[str, Mapping[str, str]] = {}) -> tuple[Recording, int]:  # noqa: B006 - read only
    """Copy every readable message of ``src`` into a new file ``out_path`` (``convert``: data → data), with
    ``src``'s metadata (metadata met after the first message is added at the end) and ``extra``."""
    info = Recording(src)
    msgs = read_recording(src, info)
    first = next(msgs, None)  # the metadata records come before the first message
    w = RecordingWriter(out_path, compression=compression, message_encoding=message_encoding, metadata=info.metadata)
    written = set(info.metadata)
    n = 0
    try:
        for m in ([first] if first is not None else []):
            w.write(m.key, m.data if convert is None else convert(m), m.log_ns, m.publish_ns, m.sequence,
                    m.channel if convert is None else _json_channel(m.channel))  # fmt: skip
            n += 1
        for m in msgs:
            w.write(m.key, m.data if convert is None else convert(m), m.log_ns, m.publish_ns, m.sequence,
                    m.channel if convert is None else _json_channel(m.channel))  # fmt: skip
            n += 1
        for name, data in info.metadata.items():
            if name not in written:
                w.add_metadata(name, data)
        for name, data in extra.items():
            w.add_metadata(name, {**data, "messages": str(n)})
    finally:
        w.close()
    return info, n


def _json_channel(ch: Channel) -> Channel | None:
    """The recorded channel's schema for its JSON copy (it describes the same maps), if it has a JSON Schema."""
    return ch if ch.schema_encoding == JSONSCHEMA else None


def recover(path: str | Path, out: str | Path | None = None, *, compression: str = "zstd") -> dict[str, Any]:
    """Rewrite a recording cut short (no footer) as a complete file: every message up to the last whole
    chunk, its metadata, a ``recovered`` record. ``out`` None: replace ``path`` (atomically)."""
    src = Path(path)
    dst = Path(out) if out is not None else src
    tmp = dst.with_name(dst.name + ".recovering")
    info, n = _copy(src, tmp, message_encoding=MSGPACK, compression=compression,
                    extra={"recovered": {"from": str(src)}})  # fmt: skip
    os.replace(tmp, dst)
    return {"path": str(dst), "messages": n, "was_complete": info.complete, "stopped_at": info.error}


def _to_json(m: RecordedMessage) -> bytes:
    try:
        obj = msgpack.unpackb(m.data, raw=False, strict_map_key=False)
    except Exception:  # noqa: BLE001 - not msgpack: keep it visible
        obj = {"raw_hex": m.data.hex()}
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_json_default).encode()


def _json_default(v: Any) -> Any:
    if isinstance(v, bytes | bytearray):
        return v.hex()
    raise TypeError(f"{type(v).__name__} is not JSON serialisable")


def export_json(path: str | Path, out: str | Path, *, compression: str = "zstd") -> dict[str, Any]:
    """A copy of a recording with every message as JSON (message encoding ``json``, schema encoding
    ``jsonschema``): what Foxglove opens with every field shown. Returns counts."""
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    info, n = _copy(Path(path), tmp, message_encoding=JSON, compression=compression, convert=_to_json,
                    extra={"export": {"from": str(path)}})  # fmt: skip
    os.replace(tmp, out)
    return {"path": str(out), "messages": n, "channels": len(info.channels), "source_complete": info.complete}
