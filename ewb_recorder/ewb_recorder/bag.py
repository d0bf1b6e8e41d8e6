"""rosbag2-compatible MCAP bags without rosbag2: writing, crash repair and reading (no rclpy).

Layout as rosbag2 writes it: a directory with ``metadata.yaml`` (version 9) and ``<name>_0.mcap``;
MCAP profile ``ros2``, schemas ``ros2msg`` with the complete definition (dependencies appended
after a line of 80 ``=`` and ``MSG: pkg/Type``), message encoding ``cdr``, channel metadata
``offered_qos_profiles`` and ``topic_type_hash``. Log time is the receive time, publish time the
message's own header stamp.

Crash safety: the MCAP writer (:class:`_ChunkedMcap`) hands its output a whole chunk and its
indexes in one write, and every such write is flushed and fsynced at once
(:class:`_FlushedFile`), so every completed chunk is on disk when the recorder is killed or the
power goes; :func:`repair` rebuilds summary and metadata from whatever complete records the
file holds.
"""

from __future__ import annotations

import dataclasses
import json
import os
import queue
import struct
import sys
import threading
import zlib
from array import array
from pathlib import Path
from typing import Any, Iterator

import yaml
from mcap.writer import Writer

__all__ = ['BagWriter', 'BagError', 'message_definition', 'repair', 'read_messages', 'read_raw',
           'check_bag', 'bag_metadata', 'mcap_damage', 'topic_types',
           'stamp_of_cdr', 'qos_to_dict', 'MCAP_NAME', 'mcap_files', 'free_bytes',
           'StampSpan', 'TopicStamps', 'topic_stamps', 'WALL_CLOCK_TOLERANCE_NS']

DELIMITER = '=' * 80
MCAP_NAME = 'ewb_0.mcap'


def mcap_name(index: int) -> str:
    return f'ewb_{index}.mcap'


def mcap_files(path: Path) -> list[Path]:
    """The bag's MCAP files in recording order."""
    files = [p for p in Path(path).glob('ewb_*.mcap') if p.stem.split('_')[-1].isdigit()]
    return sorted(files, key=lambda p: int(p.stem.split('_')[-1]))


class BagError(RuntimeError):
    pass


def free_bytes(path: str | Path) -> int:
    """Bytes an unprivileged writer may still put on the file system holding ``path``.

    ``path`` need not exist yet: its nearest existing ancestor is asked.
    """
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    st = os.statvfs(p)
    return st.f_bavail * st.f_frsize


class _FlushedFile:
    """A buffered file made durable after every write (an unbuffered one may write partially).

    The MCAP writer writes a whole chunk at a time, so this is one flush and one fsync per chunk
    (a few per second at 1 kHz): a completed chunk survives SIGKILL and power loss.
    """

    def __init__(self, path: Path) -> None:
        self._f = open(path, 'wb')

    def write(self, data: bytes) -> int:
        n = self._f.write(data)
        self._f.flush()
        os.fsync(self._f.fileno())
        return n

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        self._f.flush()

    def fsync(self) -> None:
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self.fsync()
        self._f.close()


def _share_dirs() -> list[Path]:
    dirs = [Path(p) / 'share' for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
            if p]
    dirs.append(Path(sys.prefix) / 'share')
    return dirs


def _find(type_name: str, suffix: str) -> Path:
    pkg, _, name = type_name.split('/')
    for share in _share_dirs():
        path = share / pkg / 'msg' / f'{name}{suffix}'
        if path.is_file():
            return path
    raise BagError(f'no installed definition for {type_name} ({suffix})')


def message_definition(type_name: str) -> tuple[str, str]:
    """(ros2msg text with dependencies, RIHS01 type hash) for ``pkg/msg/Type``."""
    desc = json.loads(_find(type_name, '.json').read_text())
    type_hash = next(h['hash_string'] for h in desc['type_hashes']
                     if h['type_name'] == type_name)
    deps = [d['type_name'] for d in desc['type_description_msg']['referenced_type_descriptions']]
    parts = [_find(type_name, '.msg').read_text()]
    for dep in deps:
        pkg, _, name = dep.split('/')
        parts.append(f'{DELIMITER}\nMSG: {pkg}/{name}\n{_find(dep, ".msg").read_text()}')
    return ''.join(p if p.endswith('\n') else p + '\n' for p in parts), type_hash


_STAMP_LE, _STAMP_BE = struct.Struct('<iI'), struct.Struct('>iI')


def stamp_of_cdr(data: bytes) -> int:
    """Header stamp in ns read straight from CDR: every EWB type (and Clock) begins with a Time.

    0 for a message too short to hold one, and for a stamp before 1970 (a bag's times are
    unsigned).
    """
    if len(data) < 12:
        return 0
    sec, nsec = (_STAMP_LE if data[1] & 1 else _STAMP_BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec if sec >= 0 else 0


_FOREVER = {'sec': 9223372036, 'nsec': 854775807}


def qos_to_dict(qos: Any) -> dict[str, Any]:
    """An rclpy QoSProfile as rosbag2's metadata writes it (version 9)."""
    def dur(d):
        ns = d.nanoseconds
        return _FOREVER if ns == 0 or ns >= 9223372036854775807 else {
            'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}
    name = lambda e: e.name.lower()  # noqa: E731
    return {'history': name(qos.history), 'depth': int(qos.depth),
            'reliability': name(qos.reliability), 'durability': name(qos.durability),
            'deadline': dur(qos.deadline), 'lifespan': dur(qos.lifespan),
            'liveliness': name(qos.liveliness),
            'liveliness_lease_duration': dur(qos.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions)}


@dataclasses.dataclass
class _Topic:
    name: str
    type_name: str
    qos: list[dict[str, Any]]
    type_hash: str
    channel_id: int = 0
    count: int = 0


#: Record opcodes of the MCAP format (version 0) that the writer emits.
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_STATISTICS = 0x06, 0x07, 0x08, 0x0B
_OP_SUMMARY_OFFSET, _OP_DATA_END = 0x0E, 0x0F
_MAGIC = b'\x89MCAP0\r\n'
#: A Message record's fixed part: opcode, record length, channel, sequence, log and publish time.
_MESSAGE = struct.Struct('<BQHIQQ')
_MESSAGE_FIXED = _MESSAGE.size - 9          # the record length counts what follows opcode+len
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
#: Completed chunks that may wait for the writer thread before the recorder waits.
QUEUED_CHUNKS = 4


def _string(text: str) -> bytes:
    raw = text.encode()
    return _U32.pack(len(raw)) + raw


def _record(op: int, body: bytes) -> bytes:
    return struct.pack('<BQ', op, len(body)) + body


def _map(pairs: list[tuple[bytes, bytes]]) -> bytes:
    body = b''.join(k + v for k, v in pairs)
    return _U32.pack(len(body)) + body


class _ChunkedMcap:
    """One MCAP file written the way the recorder needs it, at a few operations per message.

    Why not ``mcap.writer.Writer``: its ``add_message`` builds a Message object, updates
    statistics through name-mangled attributes and writes the record field by field - about
    4 us per message here, most of the recorder's own cost. This writer packs a Message record
    with one precompiled ``struct`` call into the open chunk's ``bytearray`` and appends one
    (log time, offset) pair to the channel's index; everything else happens once per chunk:
    compression, the Chunk record and its Message Index records in a single write (one flush
    and fsync per chunk with :class:`_FlushedFile`). The result is a complete, indexed MCAP
    (schemas and channels in the data section and the summary, chunk indexes, statistics,
    summary offsets, data end, footer; chunk CRCs) that ``mcap``, ``rosbags`` and
    :func:`repair` read (tested).

    Compression and the write with its fsync run on a writer thread (``ewb-bag-writer``), in
    the order they were handed over: an fsync can block for milliseconds, and at 50 k msg/s a
    reader that stops taking for 10 ms overflows its DDS shared-memory port (the samples come
    again only on the writer's next heartbeat, seconds later). At most :data:`QUEUED_CHUNKS`
    chunks wait (then the caller waits: memory stays bounded); a completed chunk is on disk
    as soon as the thread gets to it, normally at once. A write error is raised in the
    caller at the next chunk or at :meth:`finish`.
    """

    def __init__(self, out: Any, compression: str, chunk_size: int, library: str) -> None:
        self._out = out
        self._compression = compression          # 'zstd', 'lz4' or ''
        if compression == 'zstd':
            import zstandard
            self._compress: Any = zstandard.ZstdCompressor().compress
        elif compression == 'lz4':
            import lz4.frame  # type: ignore[import-untyped]
            self._compress = lz4.frame.compress
        else:
            self._compress = None
        self.chunk_size = chunk_size
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._channel_counts: dict[int, int] = {}
        self.message_count = 0
        self.start_ns: int | None = None
        self.end_ns = 0
        self._pos = 0
        self._error: BaseException | None = None
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=QUEUED_CHUNKS)
        self._thread = threading.Thread(target=self._work, name='ewb-bag-writer', daemon=True)
        self._thread.start()
        self._emit(_MAGIC + _record(_OP_HEADER, _string('ros2') + _string(library)))
        self._new_chunk()

    def _emit(self, data: bytes) -> None:
        """Write ``data`` after everything handed over before it (writer thread)."""
        self._queue.put(data)

    def _write(self, data: bytes) -> None:
        self._out.write(data)
        self._pos += len(data)

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is not None:
                continue                  # after a failure: drain, so the caller never blocks
            try:
                if isinstance(item, bytes):
                    self._write(item)
                else:
                    self._write_chunk(*item)
            except BaseException as exc:  # noqa: BLE001 - raised in the caller
                self._error = exc

    def _raise_error(self) -> None:
        if self._error is not None:
            raise self._error

    def tell(self) -> int:
        return self._pos

    def _new_chunk(self) -> None:
        self._buf = bytearray()
        self._index: dict[int, list[int]] = {}     # channel -> [log, offset, log, offset...]
        self._chunk_start: int | None = None
        self._chunk_end = 0

    def add_schema(self, schema_id: int, name: str, encoding: str, data: bytes) -> None:
        rec = _record(_OP_SCHEMA, _U16.pack(schema_id) + _string(name) + _string(encoding)
                      + _U32.pack(len(data)) + data)
        self._schemas.append(rec)
        self._emit(rec)

    def add_channel(self, channel_id: int, schema_id: int, topic: str, encoding: str,
                    metadata: dict[str, str]) -> None:
        rec = _record(_OP_CHANNEL, _U16.pack(channel_id) + _U16.pack(schema_id)
                      + _string(topic) + _string(encoding)
                      + _map([(_string(k), _string(v)) for k, v in metadata.items()]))
        self._channels.append(rec)
        self._channel_counts[channel_id] = 0
        self._emit(rec)

    def add_message(self, channel_id: int, sequence: int, log_ns: int, publish_ns: int,
                    data: bytes) -> bool:
        """Append one message; True when it completed a chunk (the file grew)."""
        buf = self._buf
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = []
        index.append(log_ns)
        index.append(len(buf))
        buf += _MESSAGE.pack(_OP_MESSAGE, _MESSAGE_FIXED + len(data), channel_id,
                             sequence & 0xFFFFFFFF, log_ns, publish_ns)
        buf += data
        if self._chunk_start is None or log_ns < self._chunk_start:
            self._chunk_start = log_ns
        if log_ns > self._chunk_end:
            self._chunk_end = log_ns
        if len(buf) >= self.chunk_size:
            self.flush_chunk()
            return True
        return False

    def flush_chunk(self) -> None:
        """Hand the open chunk and its message indexes to the writer (nothing if empty)."""
        self._raise_error()
        if self._chunk_start is None:
            return
        start, end, index = self._chunk_start, self._chunk_end, self._index
        counts = self._channel_counts
        for channel_id, pairs in index.items():
            n = len(pairs) // 2
            counts[channel_id] += n
            self.message_count += n
        self.start_ns = start if self.start_ns is None else min(self.start_ns, start)
        self.end_ns = max(self.end_ns, end)
        self._queue.put((bytes(self._buf), index, start, end))
        self._new_chunk()

    def _write_chunk(self, records: bytes, index: dict[int, list[int]], start: int,
                     end: int) -> None:
        """Compress, then write the Chunk record and its Message Index records (writer
        thread)."""
        payload = self._compress(records) if self._compress is not None else records
        chunk = _record(_OP_CHUNK, struct.pack('<QQQI', start, end, len(records),
                                               zlib.crc32(records))
                        + _string(self._compression) + _U64.pack(len(payload)) + payload)
        chunk_offset = self._pos
        index_offset = chunk_offset + len(chunk)
        index_records, offsets = [], []
        for channel_id, pairs in index.items():
            offsets.append((_U16.pack(channel_id), _U64.pack(index_offset)))
            body = struct.pack(f'<{len(pairs)}Q', *pairs)
            rec = _record(_OP_MESSAGE_INDEX, _U16.pack(channel_id) + _U32.pack(len(body)) + body)
            index_records.append(rec)
            index_offset += len(rec)
        indexes = b''.join(index_records)
        self._write(chunk + indexes)          # one write: one flush and fsync per chunk
        self._chunk_indexes.append(_record(_OP_CHUNK_INDEX, struct.pack(
            '<QQQQ', start, end, chunk_offset, len(chunk)) + _map(offsets)
            + _U64.pack(len(indexes)) + _string(self._compression)
            + struct.pack('<QQ', len(payload), len(records))))

    def drain(self) -> None:
        """Wait until everything handed over is written; stop the writer thread."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self._raise_error()

    def finish(self) -> None:
        """The last chunk, data end, summary (schemas, channels, statistics, chunk indexes),
        summary offsets and footer."""
        self.flush_chunk()
        self.drain()
        out = [_record(_OP_DATA_END, _U32.pack(0))]
        summary_start = self._pos + len(out[0])
        groups, pos = [], summary_start
        stats = _record(_OP_STATISTICS, struct.pack(
            '<QHIIIIQQ', self.message_count, len(self._schemas), len(self._channels), 0, 0,
            len(self._chunk_indexes), self.start_ns or 0, self.end_ns)
            + _map([(_U16.pack(c), _U64.pack(n)) for c, n in self._channel_counts.items()]))
        for op, records in ((_OP_SCHEMA, self._schemas), (_OP_CHANNEL, self._channels),
                            (_OP_STATISTICS, [stats]), (_OP_CHUNK_INDEX, self._chunk_indexes)):
            if not records:
                continue
            block = b''.join(records)
            groups.append(_record(_OP_SUMMARY_OFFSET, struct.pack('<BQQ', op, pos, len(block))))
            out.append(block)
            pos += len(block)
        offsets_start = pos
        out.extend(groups)
        out.append(_record(_OP_FOOTER, struct.pack('<QQI', summary_start, offsets_start, 0)))
        out.append(_MAGIC)
        self._write(b''.join(out))


class BagWriter:
    """Write one bag directory. Refuses an existing path; :meth:`close` writes the metadata.

    ``split_size_bytes`` / ``split_duration_s`` (0: never) start a new ``ewb_N.mcap`` once the
    current file has grown past the size or spans the duration, as rosbag2's splitting does;
    every file is a complete MCAP with its own schemas and channels. ``custom_data`` (strings)
    goes into ``metadata.yaml`` as rosbag2's ``custom_data``. The per-message path is
    :meth:`write`: a dict lookup, one record packed (see :class:`_ChunkedMcap`), counters.
    """

    LIBRARY = 'ewb_recorder 0.2.0'

    def __init__(self, path: str | Path, compression: str = 'zstd',
                 chunk_size: int = 256 * 1024, split_size_bytes: int = 0,
                 split_duration_s: float = 0.0, min_free_bytes: int = 0,
                 custom_data: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        self.split_size_bytes = int(split_size_bytes)
        self.split_duration_ns = int(split_duration_s * 1e9)
        self.custom_data: dict[str, str] = dict(custom_data or {})
        if self.path.exists():
            raise BagError(f'{self.path}: exists already (a bag is never overwritten)')
        try:
            free = free_bytes(self.path)
        except OSError as exc:
            raise BagError(f'{self.path}: cannot check the free space: {exc.strerror}') from None
        if free < min_free_bytes:
            raise BagError(f'{self.path}: only {free} bytes free on its file system, '
                           f'{min_free_bytes} needed to start')
        comp = {'zstd': 'zstd', 'lz4': 'lz4', 'none': ''}.get(compression)
        if comp is None:
            raise BagError(f'compression={compression!r}: expected zstd, lz4 or none')
        self._compression = comp
        self._chunk_size = chunk_size
        try:
            self.path.mkdir(parents=True)
        except OSError as exc:
            raise BagError(f'{self.path}: cannot create the bag: {exc.strerror}') from None
        self._topics: dict[str, _Topic] = {}
        self._definitions: dict[str, tuple[str, str]] = {}
        self.files: list[dict[str, Any]] = []
        self.closed = False
        self._open_file()

    @property
    def start_ns(self) -> int | None:
        starts = [f['start'] for f in self.files if f['start'] is not None]
        return min(starts) if starts else None

    @property
    def end_ns(self) -> int:
        return max((f['end'] for f in self.files), default=0)

    def _open_file(self) -> None:
        name = mcap_name(len(self.files))
        try:
            # A completed chunk reaches the kernel at once (survives SIGKILL).
            self._file = _FlushedFile(self.path / name)
            self._mcap = _ChunkedMcap(self._file, self._compression, self._chunk_size,
                                      self.LIBRARY)
        except OSError as exc:
            raise BagError(f'{self.path / name}: cannot create: {exc.strerror}') from None
        self._schemas: dict[str, int] = {}
        self._file_start: int | None = None
        self._split_due = False
        self.files.append({'path': name, 'start': None, 'end': 0, 'count': 0})
        for t in self._topics.values():
            self._register(t)

    def _register(self, t: _Topic) -> None:
        text, type_hash = self._definitions[t.type_name]
        schema_id = self._schemas.get(t.type_name)
        if schema_id is None:
            schema_id = self._schemas[t.type_name] = len(self._schemas) + 1
            self._mcap.add_schema(schema_id, t.type_name, 'ros2msg', text.encode())
        self._mcap.add_channel(t.channel_id, schema_id, t.name, 'cdr',
                               {'offered_qos_profiles': yaml.safe_dump(t.qos, sort_keys=False),
                                'topic_type_hash': type_hash})

    def _close_file(self) -> None:
        self._mcap.finish()
        self._file.close()
        self._update_file_entry()

    def _update_file_entry(self) -> None:
        f, m = self.files[-1], self._mcap
        f['start'], f['end'], f['count'] = m.start_ns, m.end_ns, m.message_count

    def add_topic(self, name: str, type_name: str, offered_qos: list[dict[str, Any]]) -> None:
        if name in self._topics:
            return
        if type_name not in self._definitions:
            self._definitions[type_name] = message_definition(type_name)
        t = _Topic(name, type_name, offered_qos, self._definitions[type_name][1],
                   channel_id=len(self._topics) + 1)
        self._register(t)
        self._topics[name] = t

    def has_topic(self, name: str) -> bool:
        return name in self._topics

    def write(self, topic: str, data: bytes, log_ns: int, publish_ns: int | None = None) -> None:
        t = self._topics[topic]
        if self._split_due or self.split_duration_ns:
            self._maybe_split(log_ns)
        # The file grows a chunk at a time: only then can it have passed the split size (the
        # next message opens the next file, so no file is left empty).
        if self._mcap.add_message(t.channel_id, t.count, log_ns,
                                  log_ns if publish_ns is None else publish_ns, data):
            self._split_due = bool(self.split_size_bytes
                                   and self._mcap.tell() >= self.split_size_bytes)
        t.count += 1

    def _maybe_split(self, log_ns: int) -> None:
        if self._file_start is None:
            self._file_start = log_ns
        if self._split_due or (self.split_duration_ns
                               and log_ns - self._file_start >= self.split_duration_ns):
            self._close_file()
            self._open_file()
            self._file_start = log_ns

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._close_file()
        files = self.files
        write_metadata(self.path, [(t.name, t.type_name, t.qos, t.type_hash, t.count)
                                   for t in self._topics.values()],
                       self.start_ns or 0, self.end_ns,
                       [(f['path'], f['start'] or 0, f['end'], f['count']) for f in files],
                       custom_data=self.custom_data)

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_metadata(path: Path, topics: list[tuple[str, str, list, str, int]], start_ns: int,
                   end_ns: int, files: list[tuple[str, int, int, int]] | None = None,
                   custom_data: dict[str, str] | None = None) -> None:
    """``metadata.yaml`` (rosbag2 version 9); ``custom_data``: string pairs, e.g. a snapshot's
    cause."""
    total = sum(t[4] for t in topics)
    duration = max(0, end_ns - start_ns)
    if files is None:
        files = [(MCAP_NAME, start_ns, end_ns, total)]
    info = {
        'version': 9,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start_ns},
        'message_count': total,
        'topics_with_message_count': [
            {'topic_metadata': {'name': n, 'type': ty, 'serialization_format': 'cdr',
                                'offered_qos_profiles': qos, 'type_description_hash': h},
             'message_count': c} for n, ty, qos, h, c in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f[0] for f in files],
        'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': fs},
                   'duration': {'nanoseconds': max(0, fe - fs)}, 'message_count': fc}
                  for name, fs, fe, fc in files],
        'custom_data': {str(k): str(v) for k, v in (custom_data or {}).items()},
        'ros_distro': 'jazzy',
    }
    tmp = path / 'metadata.yaml.tmp'
    tmp.write_text(yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False))
    tmp.replace(path / 'metadata.yaml')


def _salvage(mcap_path: Path) -> tuple[dict, dict, list]:
    """Every complete schema, channel and message record of a possibly truncated file."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    schemas, channels, messages = {}, {}, []
    with open(mcap_path, 'rb') as fh:
        try:
            for record in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
        except Exception:  # noqa: BLE001 - the truncated tail: keep what came before it
            pass
    return schemas, channels, messages


MAGIC = b'\x89MCAP0\r\n'


def mcap_damage(mcap_path: Path) -> str | None:
    """None for a complete MCAP file (magic at both ends, summary readable), else what is wrong."""
    from mcap.reader import make_reader
    try:
        size = mcap_path.stat().st_size
        if size == 0:
            return 'empty (zero bytes)'
        with open(mcap_path, 'rb') as fh:
            head = fh.read(len(MAGIC))
            fh.seek(max(0, size - len(MAGIC)))
            tail = fh.read(len(MAGIC))
            if head != MAGIC:
                return 'not an MCAP file'
            if tail != MAGIC:
                return 'truncated (no footer: the recorder did not close it)'
            fh.seek(0)
            if make_reader(fh).get_summary() is None:
                return 'has no summary'
    except OSError as exc:
        return exc.strerror or str(exc)
    except Exception as exc:  # noqa: BLE001 - whatever the reader refuses is damage
        return f'unreadable ({type(exc).__name__})'
    return None


def bag_metadata(path: str | Path) -> dict[str, Any]:
    """The bag's ``rosbag2_bagfile_information``; BagError naming what is wrong otherwise."""
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'{path}: not a bag directory' + ('' if path.exists() else
                                                        ' (no such directory)'))
    meta_path = path / 'metadata.yaml'
    if not meta_path.is_file():
        raise BagError(f'{path}: no metadata.yaml (an interrupted recording? run '
                       f'`ewb-bag repair {path}`)')
    try:
        data = yaml.safe_load(meta_path.read_bytes().decode('utf-8'))
    except UnicodeDecodeError:
        raise BagError(f'{meta_path}: not a text (UTF-8) file') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        line = f' at line {mark.line + 1}' if mark is not None else ''
        raise BagError(f'{meta_path}: not valid YAML{line}') from None
    except OSError as exc:
        raise BagError(f'{meta_path}: {exc.strerror or exc}') from None
    info = data.get('rosbag2_bagfile_information') if isinstance(data, dict) else None
    if not isinstance(info, dict) or not isinstance(info.get('relative_file_paths'), list) \
            or not isinstance(info.get('topics_with_message_count'), list):
        raise BagError(f'{meta_path}: not rosbag2 metadata (no rosbag2_bagfile_information '
                       'with files and topics)')
    return info


def check_bag(path: str | Path) -> dict[str, Any]:
    """Metadata of a bag whose every file is a complete MCAP; BagError naming the first bad."""
    path = Path(path)
    info = bag_metadata(path)
    for name in info['relative_file_paths']:
        damage = mcap_damage(path / str(name))
        if damage is not None:
            raise BagError(f'{path}: {name} is {damage}; `ewb-bag repair {path}` recovers '
                           'what it holds')
    return info


def topic_types(path: str | Path) -> dict[str, str]:
    """Topic -> type name, from the bag's metadata."""
    out = {}
    for t in bag_metadata(path)['topics_with_message_count']:
        md = t.get('topic_metadata', {}) if isinstance(t, dict) else {}
        if 'name' in md and 'type' in md:
            out[str(md['name'])] = str(md['type'])
    return out


def _keep_name(mcap_path: Path) -> Path:
    """Where a damaged file is kept: ``X.damaged``, or ``X.damaged.N`` - never over another."""
    candidate = mcap_path.with_name(mcap_path.name + '.damaged')
    n = 1
    while candidate.exists():
        candidate = mcap_path.with_name(f'{mcap_path.name}.damaged.{n}')
        n += 1
    return candidate


def repair(path: str | Path) -> int | None:
    """Rebuild a bag whose recorder died: complete MCAP files (summary, indexes) and
    metadata.yaml. Returns the number of messages recovered, or None if the bag is intact
    (then nothing is touched). A damaged file is kept as ``*.mcap.damaged`` (a later repair
    never overwrites an earlier one). A bag with nothing recoverable is left as it is
    (BagError).
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'{path}: not a bag directory' + ('' if path.exists() else
                                                        ' (no such directory)'))
    files = mcap_files(path)
    if not files:
        raise BagError(f'{path}: no ewb_N.mcap file: nothing to repair')
    damaged = {f: mcap_damage(f) for f in files}
    if not any(damaged.values()) and (path / 'metadata.yaml').is_file():
        try:
            bag_metadata(path)
            return None
        except BagError:
            pass                                  # the files are fine, the metadata is not
    salvaged = {f: _salvage(f) for f, why in damaged.items() if why}
    if salvaged and not any(msgs for _, _, msgs in salvaged.values()) and not any(
            why is None for why in damaged.values()):
        why = '; '.join(f'{f.name} is {w}' for f, w in damaged.items() if w)
        raise BagError(f'{path}: nothing recoverable ({why}); the bag is left as it is')
    per_file: list[tuple[str, int, int, int]] = []
    topics_all: dict[str, list[Any]] = {}
    total = 0
    for f in files:
        if f in salvaged:
            n, topics, first, last = _rebuild_file(f, *salvaged[f])
        else:
            n, topics, first, last = _summarise_file(f)
        per_file.append((f.name, first, last, n))
        total += n
        for name, type_name, qos, type_hash, count in topics:
            entry = topics_all.setdefault(name, [name, type_name, qos, type_hash, 0])
            entry[4] += count
    starts = [f[1] for f in per_file if f[3]]
    ends = [f[2] for f in per_file if f[3]]
    write_metadata(path, [tuple(t) for t in topics_all.values()], min(starts, default=0),
                   max(ends, default=0), per_file)
    return total


def _topics_of(schemas: dict, channels: dict, counts: dict) -> list:
    topics = []
    for cid, c in channels.items():
        if cid not in counts or c.schema_id not in schemas:
            continue
        qos = yaml.safe_load(c.metadata.get('offered_qos_profiles', '[]')) or []
        topics.append((c.topic, schemas[c.schema_id].name, qos,
                       c.metadata.get('topic_type_hash', ''), counts[cid]))
    return topics


def _summarise_file(mcap_path: Path) -> tuple[int, list, int, int]:
    """Counts of an intact file, from its summary (the file is not touched)."""
    from mcap.reader import make_reader
    with open(mcap_path, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    stats = summary.statistics
    counts = dict(stats.channel_message_counts) if stats else {}
    first = stats.message_start_time if stats else 0
    last = stats.message_end_time if stats else 0
    return (sum(counts.values()), _topics_of(summary.schemas, summary.channels, counts), first,
            last)


def _rebuild_file(mcap_path: Path, schemas: dict, channels: dict,
                  messages: list) -> tuple[int, list, int, int]:
    """Write the salvaged records as a complete file; the damaged one is kept beside it."""
    fixed = mcap_path.with_name(mcap_path.name + '.repaired')
    with open(fixed, 'wb') as fh:
        w = Writer(fh)
        w.start(profile='ros2', library='ewb_recorder (repair)')
        schema_ids = {sid: w.register_schema(sc.name, sc.encoding, sc.data)
                      for sid, sc in schemas.items()}
        channel_ids = {cid: w.register_channel(c.topic, c.message_encoding,
                                               schema_ids.get(c.schema_id, 0), dict(c.metadata))
                       for cid, c in channels.items() if c.schema_id in schema_ids}
        counts = {cid: 0 for cid in channel_ids}
        for m in messages:
            if m.channel_id in channel_ids:
                w.add_message(channel_ids[m.channel_id], log_time=m.log_time, data=m.data,
                              publish_time=m.publish_time, sequence=m.sequence)
                counts[m.channel_id] += 1
        w.finish()
    mcap_path.replace(_keep_name(mcap_path))
    fixed.replace(mcap_path)
    times = [m.log_time for m in messages]
    return (sum(counts.values()), _topics_of(schemas, channels, counts), min(times, default=0),
            max(times, default=0))


def read_raw(path: str | Path, log_time_order: bool = True
             ) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log_ns, cdr bytes) of every message, not decoded: in log-time order, or with
    ``log_time_order=False`` in the order the files hold them (the order they were recorded
    in, up to the recorder's take batches) - half the time: mcap's ordering merges every
    message through a heap (0.15 against 0.08 s for a 3 s run's 25 k messages)."""
    from mcap.reader import make_reader
    path = Path(path)
    for mcap_path in (mcap_files(path) if path.is_dir() else [path]):
        with open(mcap_path, 'rb') as fh:
            reader = make_reader(fh)
            for _, channel, message in reader.iter_messages(log_time_order=log_time_order):
                yield channel.topic, message.log_time, message.data


def read_raw_salvaged(path: str | Path) -> Iterator[tuple[str, int, bytes]]:
    """As :func:`read_raw` (file order), for a bag whose recorder died: every complete message
    of every file, damaged ones read up to their damage; the bag is not changed."""
    path = Path(path)
    for mcap_path in mcap_files(path):
        if mcap_damage(mcap_path) is None:
            yield from read_raw(mcap_path, log_time_order=False)
            continue
        _, channels, messages = _salvage(mcap_path)
        for m in messages:
            channel = channels.get(m.channel_id)
            if channel is not None:
                yield channel.topic, m.log_time, m.data


def read_messages(path: str | Path) -> Iterator[tuple[str, int, int, Any]]:
    """(topic, log_ns, publish_ns, decoded message) for every message, in log-time order."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    path = Path(path)
    for mcap_path in (mcap_files(path) if path.is_dir() else [path]):
        with open(mcap_path, 'rb') as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages(
                    log_time_order=True):
                yield channel.topic, message.log_time, message.publish_time, decoded


#: A header stamp within this of the time the recorder received the message was made by the
#: wall clock; a lockstep run's simulated clock starts at 0, decades away. A recorder starved of
#: CPU has logged messages 0.3 s late, never a minute.
WALL_CLOCK_TOLERANCE_NS = 60 * 1_000_000_000
#: First field types of a message that begins with its time (std_msgs/Header, or a bare Time as
#: rosgraph_msgs/Clock has): what :func:`stamp_of_cdr` reads.
_STAMP_FIELD_TYPES = ('std_msgs/Header', 'Header', 'builtin_interfaces/Time', 'time')


def _begins_with_stamp(schema: Any) -> bool:
    if schema is None or schema.encoding != 'ros2msg':
        return False
    for line in schema.data.decode('utf-8', 'replace').splitlines():
        field = line.split('#', 1)[0].split()
        if field:
            return field[0] in _STAMP_FIELD_TYPES
    return False


@dataclasses.dataclass(frozen=True)
class StampSpan:
    """Header stamps of one topic on one clock (ns)."""

    count: int
    distinct: int
    first_ns: int
    last_ns: int

    @property
    def span_s(self) -> float:
        return (self.last_ns - self.first_ns) * 1e-9

    @property
    def rate_hz(self) -> float | None:
        """Mean rate of distinct stamps, 1/s (a repeated stamp is one sample published twice,
        e.g. an end-of-run marker); None with fewer than two."""
        return (self.distinct - 1) / self.span_s if self.distinct > 1 else None

    @classmethod
    def of(cls, stamps: array) -> 'StampSpan | None':
        if not stamps:
            return None
        import numpy as np
        a = np.frombuffer(stamps, dtype=np.int64)
        return cls(len(a), int(np.unique(a).size), int(a.min()), int(a.max()))


@dataclasses.dataclass(frozen=True)
class TopicStamps:
    """What one topic's header stamps say, split by the clock that made them.

    ``simulated``: stamps far from their receive time (a lockstep run's simulated clock, where
    the stamp is the sample's simulated time); ``wall``: stamps within
    :data:`WALL_CLOCK_TOLERANCE_NS` of it (a realtime run, or a node stamping with its own
    clock). Both None for a type without a stamp.
    """

    topic: str
    count: int
    simulated: StampSpan | None
    wall: StampSpan | None


def topic_stamps(path: str | Path) -> dict[str, TopicStamps]:
    """The header stamps of every topic of a bag (or of one MCAP file), read straight from the
    CDR (nothing decoded), in the order the topics first appear."""
    from mcap.reader import make_reader
    path = Path(path)
    counts: dict[str, int] = {}
    sim: dict[str, array] = {}
    wall: dict[str, array] = {}
    stamped: dict[tuple[Path, int], bool] = {}
    for mcap_path in (mcap_files(path) if path.is_dir() else [path]):
        with open(mcap_path, 'rb') as fh:
            for schema, channel, message in make_reader(fh).iter_messages(
                    log_time_order=False):
                topic = channel.topic
                counts[topic] = counts.get(topic, 0) + 1
                key = (mcap_path, channel.id)
                if key not in stamped:
                    stamped[key] = _begins_with_stamp(schema)
                if not stamped[key]:
                    continue
                stamp = stamp_of_cdr(message.data)
                near = abs(message.log_time - stamp) <= WALL_CLOCK_TOLERANCE_NS
                (wall if near else sim).setdefault(topic, array('q')).append(stamp)
    return {t: TopicStamps(t, n, StampSpan.of(sim.get(t, array('q'))),
                           StampSpan.of(wall.get(t, array('q')))) for t, n in counts.items()}
