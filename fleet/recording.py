"""MCAP recording and reading: the thin I/O adapter under the nodes and the offline tools.

The log contract is in docs/contracts.md ("MCAP log"): topic = Zenoh key, schema encoding
``jsonschema`` (the bytes of :func:`fleet.messages.schema_json`), message encoding
``json``, ``log_time`` = receive time in Unix ns.

- :class:`Recorder` writes raw payload bytes (no re-encoding, no re-validation), one
  channel per topic, one schema per schema name. It is crash safe: a ``kill -9`` of the
  recording process loses at most about ``flush_interval`` seconds of messages (see the
  comment above :data:`DEFAULT_CHUNK_SIZE`), and :meth:`Recorder.close` writes the summary
  so the file is a complete, indexed MCAP.
- :func:`read_log` reads a log whole: through the index when the file is complete, else
  by salvaging, in file order, every whole record before the first damage (a truncated
  tail after a crash, flipped bytes). Damage never raises; a path that is not an MCAP
  file at all raises :class:`LogError`.
- :func:`iter_log` streams the messages of a log (linear, works on damaged files).
- :func:`recover` rewrites what is whole in a damaged log as a complete indexed MCAP.
"""

from __future__ import annotations

import atexit
import io
import json
import math
import os
import struct
import threading
import zlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple, cast

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from . import __version__
from .errors import FleetError
from .messages import MessageError, decode, decode_as, encode, parse_key, schema_for_key, schema_json

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_FLUSH_INTERVAL",
    "LogError",
    "LogMessage",
    "LogRead",
    "Recorder",
    "SchemaInfo",
    "iter_log",
    "read_log",
    "recover",
]


class LogError(FleetError):
    """A log cannot be read or written at all (missing, not MCAP, recorder closed/failed)."""


MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
_FOOTER_RECORD = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc
_KNOWN_OPCODES = frozenset(int(o) for o in Opcode)
_MAX_CHUNK_UNCOMPRESSED = 1 << 30  # a larger chunk header is damage, not data

# Crash safety, and why the file is chunked with small chunks plus a flush timer.
#
# The mcap Writer (mcap-python) keeps the open chunk in memory until it exceeds
# ``chunk_size``; a kill -9 loses that chunk. Since mcap 1.6, ``Writer.flush()``
# finishes the open chunk early (writes it with its message indexes) and flushes the
# stream; before that, the only public way to bound the loss was unchunked writing.
# We keep chunking, because chunks carry a CRC of their content (so a reader detects a
# damaged chunk instead of returning corrupt messages), zstd compression (JSON shrinks
# several-fold) and the chunk index (time-range queries, make_reader), and bound the
# loss twice:
#   - a background timer calls ``Writer.flush()`` every ``flush_interval`` (0.5 s), so
#     at a low message rate nothing waits in memory longer than that;
#   - ``chunk_size`` is small (64 KiB), so at a high rate the open chunk holds little
#     and the chunks complete on their own long before the timer.
# Once flushed, the bytes are in the kernel: a kill -9 of the process cannot lose
# them (os.fsync would only matter for a power cut; close() does fsync). A reader then
# finds a file that ends within or after the last chunk, and salvages every whole chunk.
# 64 KiB chunks cost about 1 % of file size in index records and little compression
# (bench/record.py); the write rate stays within a few per cent of the bare Writer.
# With an mcap older than 1.6 (no Writer.flush) the Recorder writes unchunked and the
# timer flushes the stream instead: same crash bound, no CRC, compression or index.
DEFAULT_CHUNK_SIZE = 64 * 1024
DEFAULT_FLUSH_INTERVAL = 0.5

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class SchemaInfo(NamedTuple):
    """A schema as stored in the log."""

    encoding: str
    data: bytes


# --------------------------------------------------------------------------- writing


class Recorder:
    """Record messages to an MCAP file (a context manager; thread safe).

    ``Recorder(path, flush_interval=0.5, chunk_size=64 KiB)`` opens ``path`` (refusing an
    existing file unless ``overwrite``) and writes the MCAP header. Schemas and channels
    are registered on first use. :meth:`close` (or leaving the ``with`` block, or the
    interpreter exiting) writes the summary and index.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        flush_interval: float = DEFAULT_FLUSH_INTERVAL,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        compression: str = "zstd",
        overwrite: bool = False,
    ):
        if (
            isinstance(flush_interval, bool)
            or not isinstance(flush_interval, (int, float))
            or not math.isfinite(flush_interval)
            or not 0 < flush_interval <= 60
        ):
            raise ValueError(f"flush_interval must be in (0, 60] s, got {flush_interval!r}")
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(_COMPRESSION)}, got {compression!r}")
        self.path = Path(path)
        self.flush_interval = float(flush_interval)
        self.messages_written = 0
        chunked = hasattr(Writer, "flush")
        try:
            self._stream = open(self.path, "wb" if overwrite else "xb")
        except FileExistsError:
            raise LogError(f"{self.path}: already exists (pass overwrite=True to replace it)") from None
        except OSError as e:
            raise LogError(f"{self.path}: cannot create: {e.strerror or e}") from None
        try:
            self._writer = Writer(
                self._stream,
                chunk_size=chunk_size,
                compression=_COMPRESSION[compression],
                use_chunking=chunked,
                enable_crcs=True,
            )
            self._writer.start(profile="", library=f"fleet/{__version__}")
            self._flush_writer = self._writer.flush if chunked else self._stream.flush
            self._flush_writer()
        except BaseException:
            self._stream.close()
            raise
        self._lock = threading.Lock()
        self._schema_ids: dict[str, tuple[int, bytes]] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._closed = False
        self._failure: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._flush_loop, name=f"fleet-recorder-flush:{self.path.name}", daemon=True)
        self._thread.start()
        atexit.register(self.close)

    # -- context manager
    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"Recorder({str(self.path)!r}, {state}, messages_written={self.messages_written})"

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def failure(self) -> BaseException | None:
        """The error that stopped the recording (a write, a flush, closing), or None."""
        return self._failure

    # -- internals (call with the lock held)
    def _check_open(self) -> None:
        if self._closed:
            raise LogError(f"{self.path}: recorder is closed")
        if self._failure is not None:
            raise LogError(f"{self.path}: recorder failed earlier: {self._failure}")

    def _schema_id(self, name: str, data: bytes | None = None, encoding: str = "jsonschema") -> int:
        if name == "":
            return 0
        known = self._schema_ids.get(name)
        if data is None:
            if known is not None:
                return known[0]
            data = schema_json(name)  # MessageError for an unknown schema name
        if known is not None:
            if known[1] != data:
                raise MessageError(f"{self.path}: schema {name!r} is already registered with other content")
            return known[0]
        sid = self._writer.register_schema(name=name, encoding=encoding, data=data)
        self._schema_ids[name] = (sid, data)
        return sid

    def _channel_id(self, topic: str, schema_name: str) -> int:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != schema_name:
                raise MessageError(
                    f"topic {topic!r} is recorded with schema {known[1]!r}; refusing schema {schema_name!r}"
                )
            return known[0]
        if not isinstance(topic, str) or not topic:
            raise MessageError(f"topic must be a non-empty string, got {topic!r}")
        if not isinstance(schema_name, str):
            raise MessageError(f"schema name must be a string, got {schema_name!r}")
        sid = self._schema_id(schema_name)
        cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        self._channels[topic] = (cid, schema_name)
        return cid

    def _fail(self, e: BaseException) -> LogError:
        self._failure = e
        return LogError(f"{self.path}: write failed: {e}")

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.flush_interval):
            with self._lock:
                if self._closed or self._failure is not None:
                    return
                try:
                    self._flush_writer()
                except Exception as e:  # disk full, ...: reported by the next write/close
                    self._failure = e
                    return

    # -- public API
    def register_schema(self, name: str, data: bytes, encoding: str = "jsonschema") -> None:
        """Register a schema by its bytes (for schemas outside :mod:`fleet.messages`, or to
        keep the exact bytes of another log); refuses a name already registered otherwise."""
        if not isinstance(name, str) or not name or not isinstance(data, (bytes, bytearray)):
            raise MessageError(f"schema needs a non-empty name and bytes, got {name!r}")
        with self._lock:
            self._check_open()
            self._schema_id(name, bytes(data), encoding)

    def write(
        self,
        topic: str,
        schema_name: str,
        payload: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one message: raw ``payload`` bytes on ``topic`` (registered with
        ``schema_name`` on first use; a different schema on a known topic is refused)."""
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
        if type(log_time_ns) is not int or type(publish_time_ns) is not int:
            raise MessageError(f"{topic!r}: log_time_ns and publish_time_ns must be integers [ns]")
        if not (0 <= log_time_ns < 1 << 64 and 0 <= publish_time_ns < 1 << 64):
            raise MessageError(f"{topic!r}: times must be in [0, 2**64) ns, got {log_time_ns}, {publish_time_ns}")
        if type(payload) is not bytes:
            if not isinstance(payload, (bytes, bytearray, memoryview)):
                raise MessageError(f"{topic!r}: payload must be bytes, got {type(payload).__name__}")
            payload = bytes(payload)
        with self._lock:
            if self._closed or self._failure is not None:
                self._check_open()
            known = self._channels.get(topic)
            cid = known[0] if known is not None and known[1] == schema_name else self._channel_id(topic, schema_name)
            try:
                self._writer.add_message(channel_id=cid, log_time=log_time_ns, data=payload, publish_time=publish_time_ns)
            except Exception as e:
                raise self._fail(e) from e
            self.messages_written += 1

    def write_obj(self, key: str, obj: Mapping[str, Any], log_time_ns: int) -> None:
        """Encode ``obj`` with the schema ``key`` implies (validating it) and write it."""
        name = schema_for_key(key)
        self.write(key, name, encode(name, obj), log_time_ns)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a metadata record (string keys and values) and flush it to the file."""
        if not isinstance(name, str) or not name:
            raise MessageError(f"metadata name must be a non-empty string, got {name!r}")
        items = dict(data)
        for k, v in items.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise MessageError(f"metadata {name!r}: keys and values must be strings, got {k!r}: {v!r}")
        with self._lock:
            self._check_open()
            try:
                self._writer.add_metadata(name, items)
                self._flush_writer()
            except Exception as e:
                raise self._fail(e) from e

    def flush(self) -> None:
        """Finish the open chunk and hand everything to the OS now."""
        with self._lock:
            self._check_open()
            try:
                self._flush_writer()
            except Exception as e:
                raise self._fail(e) from e

    def close(self) -> None:
        """Write the summary and index and close the file (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join()
        atexit.unregister(self.close)
        failure = self._failure
        try:
            if failure is None:
                self._writer.finish()
                self._stream.flush()
                os.fsync(self._stream.fileno())
        except Exception as e:
            failure = e
        finally:
            try:
                self._stream.close()
            except OSError as e:  # its buffered tail could not be written (disk full, file too large)
                failure = failure if failure is not None else e
        if failure is not None:
            self._failure = failure
            raise LogError(f"{self.path}: could not finish the log ({failure}); read it with read_log to salvage")


# --------------------------------------------------------------------------- reading


_UNSET: Any = object()


@dataclass
class LogMessage:
    """One recorded message. ``obj`` is ``data`` parsed as JSON (lazily, cached)."""

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    _obj: Any = field(default=_UNSET, init=False, repr=False, compare=False)

    @property
    def obj(self) -> Any:
        if self._obj is _UNSET:
            try:
                self._obj = json.loads(self.data)
            except (ValueError, RecursionError) as e:
                raise LogError(f"message on {self.topic!r} at {self.log_time_ns} ns is not JSON: {e}") from None
        return self._obj

    def decoded(self) -> dict:
        """``data`` checked against its schema (and key) by :mod:`fleet.messages`."""
        try:
            parse_key(self.topic)
        except MessageError:
            return decode_as(self.schema_name, self.data)
        return decode(self.topic, self.data)


@dataclass
class LogRead:
    """What :func:`read_log` found in a file."""

    path: Path
    messages: list[LogMessage]
    metadata: dict[str, dict[str, str]]
    schemas: dict[str, SchemaInfo]
    complete: bool
    error: str | None
    bytes_salvaged: int
    file_size: int

    @property
    def topics(self) -> list[str]:
        return sorted({m.topic for m in self.messages})


def _check_file(path: Path) -> int:
    """Size of ``path``; LogError unless it is a non-empty file starting with the MCAP magic."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except OSError as e:
        raise LogError(f"{path}: cannot read: {e.strerror or e}") from None
    if path.is_dir():
        raise LogError(f"{path}: is a directory, not an MCAP file")
    if st.st_size == 0:
        raise LogError(f"{path}: empty file, not an MCAP log")
    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError as e:
        raise LogError(f"{path}: cannot read: {e.strerror or e}") from None
    if head != MAGIC:
        if MAGIC.startswith(head):
            raise LogError(f"{path}: only {len(head)} bytes, shorter than the MCAP magic")
        raise LogError(f"{path}: not an MCAP file (bad magic)")
    return st.st_size


class _Clamped:
    """Read-only file view whose reads never ask for more than the file holds (so a damaged
    length field cannot make the mcap reader allocate gigabytes)."""

    def __init__(self, f, size: int):
        self._f = f
        self._size = size

    def read(self, n: int = -1) -> bytes:
        left = max(0, self._size - self._f.tell())
        if n is None or n < 0 or n > left:
            n = left
        return self._f.read(n)

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()

    def seekable(self) -> bool:
        return True

    def readable(self) -> bool:
        return True


def _footer_problem(f, size: int) -> str | None:
    """Why the file has no usable footer and summary (None if it has them, CRC checked)."""
    if size < 2 * len(MAGIC) + _FOOTER_RECORD:
        return f"truncated after {size} bytes (no footer)"
    f.seek(size - len(MAGIC))
    if f.read(len(MAGIC)) != MAGIC:
        return f"truncated after {size} bytes (no footer)"
    footer_at = size - len(MAGIC) - _FOOTER_RECORD
    f.seek(footer_at)
    opcode, length, summary_start, offset_start, crc = struct.unpack("<BQQQI", f.read(_FOOTER_RECORD))
    if opcode != Opcode.FOOTER or length != 20:
        return "damaged footer record"
    start = summary_start or footer_at
    if not len(MAGIC) <= start <= footer_at or not (offset_start == 0 or start <= offset_start <= footer_at):
        return "damaged footer (summary offsets outside the file)"
    if crc:
        f.seek(start)
        calc, left = 0, footer_at + _FOOTER_RECORD - 4 - start
        while left > 0:
            block = f.read(min(left, 1 << 20))
            if not block:
                return "damaged summary (short read)"
            calc = zlib.crc32(block, calc)
            left -= len(block)
        if calc != crc:
            return "damaged summary (CRC mismatch)"
    return None


def _one_line(e: BaseException) -> str:
    text = f"{type(e).__name__}: {e}".replace("\n", " ")
    return text if len(text) <= 200 else text[:197] + "..."


def _read_indexed(f, size: int, path: Path) -> LogRead:
    reader = make_reader(cast(IO[bytes], _Clamped(f, size)), validate_crcs=True)
    summary = reader.get_summary()
    messages = [
        LogMessage(ch.topic, sc.name if sc is not None else "", m.log_time, m.publish_time, bytes(m.data))
        for sc, ch, m in reader.iter_messages(log_time_order=False)
    ]
    if summary is not None and summary.statistics is not None:
        if summary.statistics.message_count != len(messages):
            raise LogError(
                f"index lists {summary.statistics.message_count} messages, chunks hold {len(messages)}"
            )
    metadata = {md.name: dict(md.metadata) for md in reader.iter_metadata()}
    schemas = {}
    if summary is not None:
        schemas = {s.name: SchemaInfo(s.encoding, bytes(s.data)) for s in summary.schemas.values()}
    return LogRead(path, messages, metadata, schemas, True, None, size, size)


class _ScanState:
    def __init__(self) -> None:
        self.metadata: dict[str, dict[str, str]] = {}
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.good_end = len(MAGIC)  # end of the last whole record
        self.damage: str | None = None
        self.data_end = False  # the whole data section was read
        self.tail_magic = False  # the file ends with the MCAP magic
        self.skipped: list[str] = []  # damaged records passed over without losing messages


def _to_message(st: _ScanState, rec: Message) -> LogMessage:
    ch = st.channels.get(rec.channel_id)
    if ch is None:
        raise ValueError(f"message on unknown channel {rec.channel_id}")
    sc = st.schemas.get(ch.schema_id) if ch.schema_id else None
    return LogMessage(ch.topic, sc.name if sc is not None else "", rec.log_time, rec.publish_time, bytes(rec.data))


def _add_schema_or_channel(st: _ScanState, rec) -> None:
    if isinstance(rec, Schema):
        st.schemas[rec.id] = rec
    elif isinstance(rec, Channel):
        if rec.schema_id and rec.schema_id not in st.schemas:
            raise ValueError(f"channel {rec.topic!r} names unknown schema {rec.schema_id}")
        st.channels[rec.id] = rec


def _record_head(f, pos: int, size: int, first: bool, tail_magic: bool) -> tuple[int, int, str] | str:
    """(opcode, length, opcode name) of the record at ``pos``, its 9-byte head read from
    ``f``; or, as a string, why no whole record starts there: the file ends (no footer,
    a partial head), an opcode our files never have (framing damage; the first record
    must be the header), a length past the end of the file (a cut tail, or a damaged
    length when the file still ends with the magic)."""
    if pos >= size:
        return f"truncated after {size} bytes (no footer)"
    head = f.read(9)
    if len(head) < 9:
        return f"truncated after {size} bytes (partial record at byte {pos})"
    opcode, length = struct.unpack("<BQ", head)
    name = Opcode(opcode).name if opcode in _KNOWN_OPCODES else f"0x{opcode:02x}"
    if opcode not in _KNOWN_OPCODES or (first and opcode != Opcode.HEADER):
        return f"damaged at byte {pos}: unexpected record opcode {name}"
    if length > size - pos - 9:
        if tail_magic:  # the file ends like a whole MCAP: a damaged length, not a cut
            return f"damaged at byte {pos}: {name} record runs past the end of the file"
        return f"truncated after {size} bytes (partial {name} record at byte {pos})"
    return opcode, length, name


# The records of the data section, one reader per kind: (scan state, the record's body
# as a stream, its length, its position) -> the whole messages it holds. Raising means
# damage, and the scan stops there.


def _chunk_record(st: _ScanState, rs, length: int, pos: int) -> list[LogMessage]:
    """A chunk is all or nothing: its CRC, its decompression and each record in it."""
    chunk = Chunk.read(rs)
    if chunk.uncompressed_size > _MAX_CHUNK_UNCOMPRESSED:
        raise ValueError(f"chunk claims {chunk.uncompressed_size} bytes")
    batch = []
    for rec in breakup_chunk(chunk, validate_crc=True):
        if isinstance(rec, Message):
            batch.append(_to_message(st, rec))
        else:
            _add_schema_or_channel(st, rec)
    return batch


def _message_record(st: _ScanState, rs, length: int, pos: int) -> list[LogMessage]:
    if length < 22:
        raise ValueError("short message record")
    return [_to_message(st, Message.read(rs, length))]


def _schema_record(st: _ScanState, rs, length: int, pos: int) -> list[LogMessage]:
    _add_schema_or_channel(st, Schema.read(rs))
    return []


def _channel_record(st: _ScanState, rs, length: int, pos: int) -> list[LogMessage]:
    _add_schema_or_channel(st, Channel.read(rs))
    return []


def _metadata_record(st: _ScanState, rs, length: int, pos: int) -> list[LogMessage]:
    try:
        md = Metadata.read(rs)
        st.metadata[md.name] = dict(md.metadata)
    except Exception as e:  # framing is intact (the length was): skip it, lose no message
        st.skipped.append(f"damaged METADATA record at byte {pos} skipped ({_one_line(e)})")
    return []


def _no_messages(st: _ScanState, rs, length: int, pos: int) -> list[LogMessage]:
    """Header, indexes, attachments, statistics: nothing to keep."""
    return []


_RECORD_READERS: dict[int, Callable[[_ScanState, Any, int, int], list[LogMessage]]] = {
    Opcode.CHUNK: _chunk_record,
    Opcode.MESSAGE: _message_record,
    Opcode.SCHEMA: _schema_record,
    Opcode.CHANNEL: _channel_record,
    Opcode.METADATA: _metadata_record,
}


def _scan(f, size: int, st: _ScanState) -> Iterator[LogMessage]:
    """Every message of the data section in file order, up to the first damage.

    A linear reader like mcap's NonSeekingReader, but one that stops at damage instead of
    skipping it: a record whose length runs past the end of the file (a truncated tail),
    an unknown opcode (the MCAP spec lets readers skip those; in our files they mean
    framing damage), a chunk whose CRC or decompression fails, a message on an unknown
    channel (:func:`_record_head`, the readers of :data:`_RECORD_READERS`). A chunk is
    all or nothing, so no damaged message is ever yielded. The records themselves are
    parsed by mcap (``mcap.records``, ``breakup_chunk``).
    """
    f.seek(size - len(MAGIC))
    st.tail_magic = size >= 2 * len(MAGIC) and f.read(len(MAGIC)) == MAGIC
    f.seek(len(MAGIC))
    pos = len(MAGIC)
    first = True
    while True:
        head = _record_head(f, pos, size, first, st.tail_magic)
        if isinstance(head, str):
            st.damage = head
            return
        opcode, length, name = head
        body = f.read(length)
        first = False
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            st.good_end = pos + 9 + length
            st.data_end = True
            return
        try:
            batch = _RECORD_READERS.get(opcode, _no_messages)(st, _stream(body), length, pos)
        except Exception as e:
            st.damage = f"damaged {name} record at byte {pos} ({_one_line(e)})"
            return
        pos += 9 + length
        st.good_end = pos
        yield from batch


def _stream(body: bytes):
    return ReadDataStream(io.BytesIO(body))


def read_log(path: str | os.PathLike) -> LogRead:
    """Read a whole log: through its index when complete, else by salvage (never raising
    on damage; :class:`LogError` only when ``path`` is not an MCAP file at all)."""
    path = Path(path)
    size = _check_file(path)
    with open(path, "rb") as f:
        problem = _footer_problem(f, size)
        if problem is None:
            try:
                f.seek(0)
                return _read_indexed(f, size, path)
            except Exception as e:
                problem = f"index unreadable ({_one_line(e)})"
        st = _ScanState()
        messages = list(_scan(_Clamped(f, size), size, st))
    error = st.damage if st.damage is not None else f"{problem}; data section whole"
    if st.skipped:
        error = "; ".join([error] + st.skipped)
    schemas = {s.name: SchemaInfo(s.encoding, bytes(s.data)) for s in st.schemas.values()}
    return LogRead(path, messages, st.metadata, schemas, False, error, st.good_end, size)


def iter_log(path: str | os.PathLike) -> Iterator[LogMessage]:
    """Stream the messages of a log in file order (linear scan, no index; on a damaged
    file it stops at the damage, like :func:`read_log`'s salvage)."""
    path = Path(path)
    size = _check_file(path)
    with open(path, "rb") as f:
        yield from _scan(_Clamped(f, size), size, _ScanState())


def recover(src: str | os.PathLike, dst: str | os.PathLike, *, overwrite: bool = False) -> int:
    """Write every whole message (and the metadata and schemas) of ``src`` to ``dst`` as a
    complete indexed MCAP; returns the number of messages copied. ``dst`` gets a
    ``fleet.recovery`` metadata record saying what was salvaged."""
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve() or (dst.exists() and src.exists() and os.path.samefile(src, dst)):
        raise LogError(f"{dst}: recover() will not write over its source")
    log = read_log(src)
    with Recorder(dst, overwrite=overwrite) as rec:
        for name, info in log.schemas.items():
            rec.register_schema(name, info.data, info.encoding)
        for name, md in log.metadata.items():
            rec.add_metadata(name, md)
        rec.add_metadata(
            "fleet.recovery",
            {
                "source": str(src),
                "complete": "true" if log.complete else "false",
                "error": log.error or "",
                "bytes_salvaged": str(log.bytes_salvaged),
                "file_size": str(log.file_size),
                "messages": str(len(log.messages)),
            },
        )
        for m in log.messages:
            rec.write(m.topic, m.schema_name, m.data, m.log_time_ns, m.publish_time_ns)
    return len(log.messages)
