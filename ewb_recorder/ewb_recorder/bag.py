"""rosbag2-compatible MCAP bags without rosbag2: writing, crash repair and reading (no rclpy).

Layout as rosbag2 writes it: a directory with ``metadata.yaml`` (version 9) and ``<name>_0.mcap``;
MCAP profile ``ros2``, schemas ``ros2msg`` with the complete definition (dependencies appended
after a line of 80 ``=`` and ``MSG: pkg/Type``), message encoding ``cdr``, channel metadata
``offered_qos_profiles`` and ``topic_type_hash``. Log time is the receive time, publish time the
message's own header stamp.

Crash safety: the MCAP writer hands its output a whole chunk at a time, and every such write is
flushed and fsynced at once (:class:`_FlushedFile`), so every completed chunk is on disk when the
recorder is killed or the power goes; :func:`repair` rebuilds summary and metadata from
whatever complete records the file holds.
"""

from __future__ import annotations

import dataclasses
import json
import os
import struct
import sys
from pathlib import Path
from typing import Any, Iterator

import yaml
from mcap.writer import CompressionType, Writer

__all__ = ['BagWriter', 'BagError', 'message_definition', 'repair', 'read_messages', 'read_raw',
           'stamp_of_cdr', 'qos_to_dict', 'MCAP_NAME', 'mcap_files', 'free_bytes']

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


def stamp_of_cdr(data: bytes) -> int:
    """Header stamp in ns read straight from CDR: every EWB type (and Clock) begins with a Time."""
    if len(data) < 12:
        return 0
    little = data[1] & 1
    sec, nsec = struct.unpack('<iI' if little else '>iI', data[4:12])
    return sec * 1_000_000_000 + nsec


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
    channel_id: int
    qos: list[dict[str, Any]]
    type_hash: str
    count: int = 0


class BagWriter:
    """Write one bag directory. Refuses an existing path; :meth:`close` writes the metadata.

    ``split_size_bytes`` / ``split_duration_s`` (0: never) start a new ``ewb_N.mcap`` once the
    current file has grown past the size or spans the duration, as rosbag2's splitting does;
    every file is a complete MCAP with its own schemas and channels.
    """

    def __init__(self, path: str | Path, compression: str = 'zstd',
                 chunk_size: int = 256 * 1024, split_size_bytes: int = 0,
                 split_duration_s: float = 0.0, min_free_bytes: int = 0) -> None:
        self.path = Path(path)
        self.split_size_bytes = int(split_size_bytes)
        self.split_duration_ns = int(split_duration_s * 1e9)
        if self.path.exists():
            raise BagError(f'{self.path}: exists already (a bag is never overwritten)')
        try:
            free = free_bytes(self.path)
        except OSError as exc:
            raise BagError(f'{self.path}: cannot check the free space: {exc.strerror}') from None
        if free < min_free_bytes:
            raise BagError(f'{self.path}: only {free} bytes free on its file system, '
                           f'{min_free_bytes} needed to start')
        comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}.get(compression)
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
        self.start_ns: int | None = None
        self.end_ns = 0
        self.closed = False
        self._open_file()

    def _open_file(self) -> None:
        name = mcap_name(len(self.files))
        try:
            # A completed chunk reaches the kernel at once (survives SIGKILL).
            self._file = _FlushedFile(self.path / name)
        except OSError as exc:
            raise BagError(f'{self.path / name}: cannot create: {exc.strerror}') from None
        self._writer = Writer(self._file, chunk_size=self._chunk_size,
                              compression=self._compression)
        self._writer.start(profile='ros2', library='ewb_recorder 0.1.0')
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.files.append({'path': name, 'start': None, 'end': 0, 'count': 0})
        for t in self._topics.values():
            self._register(t.name, t.type_name, t.qos)

    def _register(self, name: str, type_name: str, qos: list[dict[str, Any]]) -> None:
        text, type_hash = self._definitions[type_name]
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            schema_id = self._writer.register_schema(type_name, 'ros2msg', text.encode())
            self._schemas[type_name] = schema_id
        self._channels[name] = self._writer.register_channel(
            name, 'cdr', schema_id,
            {'offered_qos_profiles': yaml.safe_dump(qos, sort_keys=False),
             'topic_type_hash': type_hash})

    def _close_file(self) -> None:
        self._writer.finish()
        self._file.close()

    def _maybe_split(self, log_ns: int) -> None:
        f = self.files[-1]
        if f['count'] == 0:
            return
        if ((self.split_size_bytes and self._file.tell() >= self.split_size_bytes)
                or (self.split_duration_ns and log_ns - f['start'] >= self.split_duration_ns)):
            self._close_file()
            self._open_file()

    def add_topic(self, name: str, type_name: str, offered_qos: list[dict[str, Any]]) -> None:
        if name in self._topics:
            return
        if type_name not in self._definitions:
            self._definitions[type_name] = message_definition(type_name)
        self._register(name, type_name, offered_qos)
        self._topics[name] = _Topic(name, type_name, 0, offered_qos,
                                    self._definitions[type_name][1])

    def has_topic(self, name: str) -> bool:
        return name in self._topics

    def write(self, topic: str, data: bytes, log_ns: int, publish_ns: int | None = None) -> None:
        self._maybe_split(log_ns)
        t = self._topics[topic]
        self._writer.add_message(self._channels[topic], log_time=log_ns, data=data,
                                 publish_time=publish_ns if publish_ns is not None else log_ns,
                                 sequence=t.count)
        t.count += 1
        f = self.files[-1]
        f['count'] += 1
        f['start'] = log_ns if f['start'] is None else f['start']
        f['end'] = max(f['end'], log_ns)
        if self.start_ns is None:
            self.start_ns = log_ns
        self.end_ns = max(self.end_ns, log_ns)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._close_file()
        write_metadata(self.path, [(t.name, t.type_name, t.qos, t.type_hash, t.count)
                                   for t in self._topics.values()],
                       self.start_ns or 0, self.end_ns,
                       [(f['path'], f['start'] or 0, f['end'], f['count']) for f in self.files])

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_metadata(path: Path, topics: list[tuple[str, str, list, str, int]], start_ns: int,
                   end_ns: int, files: list[tuple[str, int, int, int]] | None = None) -> None:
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
        'custom_data': {},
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


def repair(path: str | Path) -> int:
    """Rebuild a bag whose recorder died: complete MCAP files (summary, indexes) and
    metadata.yaml. Returns the number of messages recovered. Files that were closed properly
    are read as they are; a damaged one is kept as ``*.mcap.damaged``.
    """
    path = Path(path)
    files = mcap_files(path)
    if not files:
        raise BagError(f'{path}: no ewb_N.mcap file')
    per_file, topics_all, total = [], {}, 0
    for f in files:
        n, topics, first, last = _repair_file(f)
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


def _repair_file(mcap_path: Path) -> tuple[int, list, int, int]:
    schemas, channels, messages = _salvage(mcap_path)
    fixed = mcap_path.with_name(mcap_path.name + '.repaired')
    with open(fixed, 'wb') as fh:
        w = Writer(fh)
        w.start(profile='ros2', library='ewb_recorder 0.1.0 (repair)')
        schema_ids = {sid: w.register_schema(s.name, s.encoding, s.data)
                      for sid, s in schemas.items()}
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
    mcap_path.replace(mcap_path.with_name(mcap_path.name + '.damaged'))
    fixed.replace(mcap_path)
    times = [m.log_time for m in messages]
    topics = []
    for cid, c in channels.items():
        if cid not in channel_ids:
            continue
        qos = yaml.safe_load(c.metadata.get('offered_qos_profiles', '[]')) or []
        topics.append((c.topic, schemas[c.schema_id].name, qos,
                       c.metadata.get('topic_type_hash', ''), counts[cid]))
    return sum(counts.values()), topics, min(times, default=0), max(times, default=0)


def read_raw(path: str | Path) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log_ns, cdr bytes) of every message, in log-time order, not decoded."""
    from mcap.reader import make_reader
    path = Path(path)
    for mcap_path in (mcap_files(path) if path.is_dir() else [path]):
        with open(mcap_path, 'rb') as fh:
            reader = make_reader(fh)
            for _, channel, message in reader.iter_messages(log_time_order=True):
                yield channel.topic, message.log_time, message.data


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
