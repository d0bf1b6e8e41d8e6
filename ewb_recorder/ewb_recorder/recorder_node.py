"""Recorder node (``ewb-recorder``; ``ros2 run ewb_recorder recorder``).

Records every EWB topic of every corner in ``corners`` (or the ``topics`` list, or every topic
whose name matches ``topic_regex``): serialized messages as they arrive (never deserialized),
receive time as log time, header stamp as publish time, the offered QoS of the publishers in the
metadata. A channel is registered when its topic's first message arrives, so publishers that
appear later are recorded; with ``topic_regex`` the graph is also searched for new matching
topics every ``discovery_period_s``.

Modes
-----
continuous
    One rosbag2-layout MCAP bag at ``output``. ``~/pause`` and ``~/resume`` (std_srvs/Trigger)
    stop and restart the writing (``start_paused`` starts paused); what arrives meanwhile is
    counted (``paused_messages``), never buffered.
snapshot
    Nothing is written until asked: the last ``snapshot_s`` of every recorded topic stay in a
    ring in memory, bounded by ``snapshot_max_bytes`` as well (:mod:`ewb_recorder.snapshot`).
    ``~/snapshot`` (std_srvs/Trigger) writes the ring at once and answers with the bag's path;
    a status on /diagnostics that rises into ``trigger_levels`` (default ERROR), from a node in
    ``trigger_names`` (default: any but this recorder), writes ``[event - snapshot_s,
    event + post_event_s]`` once the post-event seconds have passed. Every snapshot is its own
    bag directory under ``output``, named ``ewb_snapshot_<UTC time>_<cause>``, with the cause,
    trigger and window in ``metadata.yaml``'s ``custom_data``. A failed snapshot (a full disk)
    is an ERROR on /diagnostics naming it; the ring keeps recording.

Disk space: the node refuses to start with less than ``min_free_bytes`` free, reports WARN on
/diagnostics below ``warn_free_bytes``, and in continuous mode a write error (a full disk) is an
ERROR on /diagnostics naming the bag, then exit code 1 - never a silent stop. What is already on
disk stays there: every completed chunk was fsynced, and ``ewb-bag repair`` rebuilds the summary
and ``metadata.yaml`` from it.

Hot path (``bench/bench_recorder.py`` says where the time goes): one closure per topic, made
once, that stamps and hands the bytes to :meth:`BagWriter.write` (or the ring); nothing per
message is looked up that could be looked up at subscription time.
"""

from __future__ import annotations

import dataclasses
import datetime
import queue
import re
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from ewb_msgs_py import interface as ifc
from ewb_recorder.bag import (BagError, BagWriter, free_bytes, message_definition, qos_to_dict,
                              stamp_of_cdr)
from ewb_recorder.snapshot import (LEVEL_NAMES, LevelTrigger, Snapshot, Snapshotter,
                                   parse_levels, parse_names)
from rclpy.node import Node

from ewb_runtime.config import CommonConfig, param
from ewb_runtime.node import enter_loop, node_parts
from ewb_runtime.parameters import ParamSpec, config_from_values, specs_of
from ewb_runtime.process import running
from ewb_runtime.signals import STOP
from ewb_runtime.status import Level
from ewb_runtime.take_loop import TakeLoop

__all__ = ['RecorderConfig', 'RecorderNode', 'main', 'recorded_topics', 'reader_qos',
           'recorder_specs']

#: Diagnostics period, s.
STATUS_PERIOD_S = 1.0
#: The recorder's take batching (``take_batch_s``). Taking each message as it arrived woke the
#: recorder's main thread for nearly every one of the ~8 samples per period and corner: half
#: of its CPU (lockstep, four corners: 205 of 415 us per period) and a context switch on the
#: two cores the loops share. Batched over 2 ms the recorder's main thread took half the CPU,
#: lockstep ran 8-12 % faster for one corner and 5-6 % for four (2026-12-14, 3 runs each).
#: Nothing is lost meanwhile: the shallowest reader history (1000 samples) holds 1 s of the
#: busiest topic, and the log time is the reception time DDS stamped, not the take.
TAKE_BATCH_S = 0.002
#: History kept per discovered topic between two takes (the EWB topics use their own QoS).
DISCOVERED_DEPTH = 1000
#: /diagnostics as the suite reads it (reliable, volatile), but 1000 deep: the writers keep 10,
#: and a recorder that falls behind (normal priority on a loaded machine) must not lose the
#: ERROR that a snapshot is for. The depth does not take part in QoS matching.
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                             reliability=ifc.DIAGNOSTICS_QOS.reliability,
                             durability=ifc.DIAGNOSTICS_QOS.durability)
#: The clocks likewise: best effort and volatile as every clock reader, but 1000 deep (the
#: suite's readers keep only the newest sample; a recording wants every one that arrives).
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ifc.CLOCK_QOS.reliability,
                       durability=ifc.CLOCK_QOS.durability)


def reader_qos(topic: str) -> QoSProfile:
    """How the recorder and the live view read an EWB topic: the suite's QoS, deeper for
    /diagnostics, the clocks and the demand."""
    rel = ifc.relative_topic(topic)
    if rel == ifc.DIAGNOSTICS:
        return DIAGNOSTICS_QOS
    if rel in (ifc.CLOCK, ifc.CORNER_CLOCK):
        return CLOCK_QOS
    if rel == ifc.CLAMP_FORCE_DEMAND:
        # As deep as the control topics: a reader 100 deep dropped demands whenever the
        # recorder fell 100 samples behind - 66 ms of a starved recorder in a lockstep run.
        return ifc.DEEP_DEMAND_QOS
    return ifc.qos_for(topic)


#: A snapshot is written this long after its window closed: what DDS received up to the end of
#: the window has been taken by then.
SNAPSHOT_GRACE_S = 0.2
#: Take rounds after a stop request for what DDS already holds (each takes all that is ready).
DRAIN_ROUNDS = 100
#: How long a ~/snapshot call waits for its bag, s (beyond the time to write it).
SERVICE_WAIT_S = 30.0
_DEFAULT_TOPICS = ','.join([*ifc.CORNER_TOPICS, ifc.DIAGNOSTICS, ifc.CLOCK])
_LEVEL_OF = {v: k for k, v in LEVEL_NAMES.items()}


@dataclasses.dataclass(frozen=True)
class RecorderConfig:
    output: str = dataclasses.field(default='', metadata=param(
        'continuous: the bag directory to create (must not exist); snapshot: the directory '
        'that receives one bag directory per snapshot (created if missing).'))
    mode: str = dataclasses.field(default='continuous', metadata=param(
        'continuous: everything into one bag; snapshot: the last snapshot_s in memory, '
        'written on ~/snapshot or a diagnostics event.', choices=('continuous', 'snapshot')))
    corners: str = dataclasses.field(default='', metadata=param(
        'Comma-separated corner namespaces (fl,fr,rl,rr); empty: the topics without a '
        'namespace.'))
    topics: str = dataclasses.field(default=_DEFAULT_TOPICS, metadata=param(
        'Comma-separated EWB topics to record (relative names are recorded in every corner).'))
    topic_regex: str = dataclasses.field(default='', metadata=param(
        'If set, record every topic whose name matches this regular expression (re.search), '
        'of any installed type, instead of `topics`.'))
    discovery_period_s: float = dataclasses.field(default=0.5, metadata=param(
        'How often the graph is searched for new topics that match topic_regex, s.',
        range=(0.05, 60.0)))
    compression: str = dataclasses.field(default='zstd', metadata=param(
        'Chunk compression.', choices=('zstd', 'lz4', 'none')))
    chunk_size_bytes: int = dataclasses.field(default=262144, metadata=param(
        'MCAP chunk size; at most this much is lost when the recorder is killed.',
        range=(1024, 64 * 1024 * 1024)))
    split_size_bytes: int = dataclasses.field(default=0, metadata=param(
        'Continuous: start a new file past this size (0: never).', range=(0, 2 ** 40)))
    split_duration_s: float = dataclasses.field(default=0.0, metadata=param(
        'Continuous: start a new file after this much time (0: never).', range=(0.0, 1.0e6)))
    min_free_bytes: int = dataclasses.field(default=1 << 20, metadata=param(
        'Refuse to start (and a snapshot to be written) with less free space than this.',
        range=(0, 2 ** 50)))
    warn_free_bytes: int = dataclasses.field(default=64 << 20, metadata=param(
        'WARN on /diagnostics below this much free space.', range=(0, 2 ** 50)))
    start_paused: bool = dataclasses.field(default=False, metadata=param(
        'Start paused (~/resume starts the recording).'))
    snapshot_s: float = dataclasses.field(default=10.0, metadata=param(
        'Snapshot: seconds of every topic kept in memory (by receive time), s.',
        range=(0.001, 86400.0)))
    snapshot_max_bytes: int = dataclasses.field(default=256 << 20, metadata=param(
        'Snapshot: hard bound on the memory ring, bytes (payload plus 200 bytes per '
        'message); the oldest messages go first.', range=(4096, 2 ** 40)))
    post_event_s: float = dataclasses.field(default=2.0, metadata=param(
        'Snapshot: seconds after a diagnostics event included in its snapshot, s.',
        range=(0.0, 3600.0)))
    trigger_levels: str = dataclasses.field(default='ERROR', metadata=param(
        'Snapshot: diagnostics levels that trigger a snapshot when a status rises into them '
        '(comma list of WARN, ERROR, STALE; empty: no diagnostics trigger).'))
    trigger_names: str = dataclasses.field(default='', metadata=param(
        'Snapshot: status names (node FQNs, e.g. /fl/ewb_controller) that may trigger; '
        'empty: every node but this recorder.'))
    take_batch_s: float = dataclasses.field(default=TAKE_BATCH_S, metadata=param(
        'After a wake-up that took messages, wait this long before taking again, s: the next '
        'wake-up takes what arrived meanwhile. Log times stay DDS reception times. 0: take '
        'each message as it arrives.', range=(0.0, 0.02), runtime=True))


def _starts_with_stamp(msg_type: Any) -> bool:
    """Whether the CDR of this type begins with a time stamp (a Header or a Time first)."""
    fields = list(msg_type.get_fields_and_field_types().values())
    return bool(fields) and fields[0] in ('std_msgs/Header', 'builtin_interfaces/Time')


def recorded_topics(corners: str, topics: str) -> list[str]:
    """Resolved names: every relative topic in every corner, absolute ones once."""
    names = [t.strip() for t in topics.split(',') if t.strip()]
    spaces = [c.strip() for c in corners.split(',') if c.strip()] or ['']
    out: list[str] = []
    for t in names:
        for ns in ([''] if t.startswith('/') else spaces):
            resolved = ifc.topic_in(ns, t)
            if resolved not in out:
                out.append(resolved)
    return out


def _slug(text: str) -> str:
    return re.sub(r'[^A-Za-z0-9]+', '_', text).strip('_').lower()[:60] or 'event'


def snapshot_dir_name(event_ns: int, cause: str) -> str:
    """``ewb_snapshot_<UTC time to the ms>_<cause slug>``."""
    t = datetime.datetime.fromtimestamp(event_ns / 1e9, tz=datetime.timezone.utc)
    return f'ewb_snapshot_{t:%Y%m%dT%H%M%S}.{t.microsecond // 1000:03d}Z_{_slug(cause)}'


@dataclasses.dataclass
class _Request:
    """A ~/snapshot call waiting for its bag (served by the loop thread)."""

    called_ns: int = dataclasses.field(default_factory=time.time_ns)
    done: threading.Event = dataclasses.field(default_factory=threading.Event)
    snapshot: Snapshot | None = None
    path: str = ''
    error: str = ''


def recorder_specs() -> list[ParamSpec]:
    return [*specs_of(CommonConfig), *specs_of(RecorderConfig)]


def check_recorder_values(v: dict[str, Any]) -> None:
    config_from_values(RecorderConfig, v)
    if not v['output']:
        raise ValueError("output='': a bag directory is required")
    for topic in (t.strip() for t in v['topics'].split(',') if t.strip()):
        try:
            ifc.relative_topic(topic)
        except KeyError:
            raise ValueError(f'topics: {topic!r} is not an EWB topic (use topic_regex '
                             'for others)') from None
    if v['topic_regex']:
        try:
            re.compile(v['topic_regex'])
        except re.error as exc:
            raise ValueError(f'topic_regex={v["topic_regex"]!r}: {exc}') from None
    # The ring's own checks (one line naming the field); rclpy's ranges catch most first.
    Snapshotter(v['snapshot_s'], v['snapshot_max_bytes'], v['post_event_s'])
    if v['trigger_levels'].strip():
        parse_levels(v['trigger_levels'])


def prepare_snapshot_dir(out: Path, min_free_bytes: int) -> None:
    """The directory that receives the snapshots: created, writable, with room (BagError)."""
    if out.exists() and not out.is_dir():
        raise BagError(f'{out}: exists and is not a directory (snapshot mode writes one '
                       'bag directory per snapshot into it)')
    try:
        out.mkdir(parents=True, exist_ok=True)
        free = free_bytes(out)
    except OSError as exc:
        raise BagError(f'{out}: cannot create the snapshot directory: {exc.strerror}') \
            from None
    probe = out / f'.ewb_recorder_write_test_{time.time_ns()}'
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as exc:
        raise BagError(f'{out}: cannot write snapshots there: {exc.strerror}') from None
    if free < min_free_bytes:
        raise BagError(f'{out}: only {free} bytes free on its file system, '
                       f'{min_free_bytes} needed to start')


def discover(node: Node, regex: re.Pattern[str], known: set[str] | dict[str, Any],
             unrecordable: set[str]) -> list[tuple[str, str, QoSProfile]]:
    """Topics matching ``regex`` that appeared in the graph: (topic, type, QoS to read it)."""
    found = []
    for topic, types in node.get_topic_names_and_types():
        if (topic in known or topic in unrecordable or len(types) != 1
                or not regex.search(topic)):
            continue
        offered = [info.qos_profile for info in node.get_publishers_info_by_topic(topic)]
        if not offered:
            continue
        # As rosbag2 adapts: the strongest QoS that every publisher offers.
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DISCOVERED_DEPTH,
                         reliability=(ReliabilityPolicy.RELIABLE if reliable
                                      else ReliabilityPolicy.BEST_EFFORT),
                         durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                     else DurabilityPolicy.VOLATILE))
        try:
            message_definition(types[0])          # the bag's schema needs the .msg text
        except (ValueError, BagError) as exc:
            node.get_logger().warn(f'not recording {topic}: {exc}')
            unrecordable.add(topic)
            continue
        found.append((topic, types[0], qos))
    return found


class SnapshotService:
    """Snapshot mode: the ring, the diagnostics trigger, ``~/snapshot`` calls, and writing
    each snapshot as its own bag (the loop thread writes; service calls wait for it)."""

    def __init__(self, node: 'RecorderNode', cfg: RecorderConfig) -> None:
        self.node = node
        self.cfg = cfg
        self.output = Path(cfg.output)
        prepare_snapshot_dir(self.output, cfg.min_free_bytes)
        self.snapper = Snapshotter(cfg.snapshot_s, cfg.snapshot_max_bytes, cfg.post_event_s)
        levels = parse_levels(cfg.trigger_levels) if cfg.trigger_levels.strip() \
            else frozenset()
        self.trigger = LevelTrigger(levels, parse_names(cfg.trigger_names),
                                    ignore={node.get_fully_qualified_name()})
        self.snapshots: list[str] = []
        self._requests: queue.SimpleQueue[_Request] = queue.SimpleQueue()
        self._waiting: list[_Request] = []

    def diagnostics_handler(self, into_ring: Callable[[bytes, dict[str, Any]], None]
                            ) -> Callable[[bytes, dict[str, Any]], None]:
        from rclpy.serialization import deserialize_message

        def on_diagnostics(data: bytes, info: dict[str, Any]) -> None:
            into_ring(data, info)
            if self.node.paused:
                return
            now = info.get('received_timestamp') or time.time_ns()
            for st in deserialize_message(data, ifc.DiagnosticArray).status:
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) \
                    else int(st.level)
                if self.trigger.observe(st.name, level):
                    self._event(now, f'{_LEVEL_OF.get(level, level)} {st.name}: '
                                f'{st.message}')
        return on_diagnostics

    def _event(self, now_ns: int, cause: str) -> None:
        joined = self.snapper.pending is not None
        self.snapper.event(now_ns, cause)
        self.node.get_logger().warn(f'snapshot {"joined by" if joined else "triggered by"} '
                                    f'{cause}' + ('' if joined else
                                                  f'; written in {self.cfg.post_event_s:g} s'))

    def on_service(self, request: Any, response: Any) -> Any:
        req = _Request()
        self._requests.put(req)
        wait = SERVICE_WAIT_S + self.cfg.post_event_s
        if not req.done.wait(wait):
            response.success, response.message = False, f'no snapshot within {wait:g} s'
        elif req.error:
            response.success, response.message = False, req.error
        else:
            response.success, response.message = True, req.path
        return response

    def serve(self) -> float:
        """Start requested snapshots, write due ones; returns how long the loop may wait."""
        snapper = self.snapper
        while True:
            try:
                req = self._requests.get_nowait()
            except queue.Empty:
                break
            # The window ends when the service was called, not when this loop got to it.
            req.snapshot = snapper.event(req.called_ns, 'service call ~/snapshot',
                                         trigger='service', post=False)
            self._waiting.append(req)
        now = time.time_ns() - int(SNAPSHOT_GRACE_S * 1e9)
        snap = snapper.due(now)
        if snap is not None:
            self.write(snap, complete=True)
        pending = snapper.pending
        if pending is None:
            return 0.1
        return max(0.0, min(0.1, (pending.end_ns - now) * 1e-9))

    def write(self, snap: Snapshot, complete: bool) -> None:
        cfg, node = self.cfg, self.node
        base = path = self.output / snapshot_dir_name(snap.event_ns, snap.cause.split(':')[0])
        n = 1
        while path.exists():
            n += 1
            path = base.with_name(f'{base.name}_{n}')
        custom = {
            'ewb_snapshot_cause': snap.cause,
            'ewb_snapshot_causes': ' | '.join(snap.causes),
            'ewb_snapshot_trigger': snap.trigger,
            'ewb_snapshot_event_ns': str(snap.event_ns),
            'ewb_snapshot_start_ns': str(snap.start_ns),
            'ewb_snapshot_end_ns': str(snap.end_ns),
            'ewb_snapshot_s': repr(cfg.snapshot_s),
            'ewb_post_event_s': repr(cfg.post_event_s if snap.trigger != 'service' else 0.0),
            'ewb_snapshot_truncated': 'true' if snap.truncated else 'false',
            'ewb_snapshot_complete': 'true' if complete else 'false',
        }
        error = ''
        try:
            writer = BagWriter(path, cfg.compression, cfg.chunk_size_bytes,
                               min_free_bytes=cfg.min_free_bytes, custom_data=custom)
            try:
                for topic in dict.fromkeys(e[2] for e in snap.entries):
                    writer.add_topic(topic, node.types[topic], node.qos_seen.get(topic, []))
                write = writer.write
                for log_ns, publish_ns, topic, data in snap.entries:
                    write(topic, data, log_ns, publish_ns)
            finally:
                writer.close()
        except (OSError, BagError) as exc:
            reason = getattr(exc, 'strerror', None) or str(exc)
            error = f'snapshot {path} failed: {reason} ({snap.cause})'
            node.status.set_state('snapshot', Level.ERROR, error)
        else:
            self.snapshots.append(str(path))
            node.status.resolve_state('snapshot', f'snapshot {path} written')
            cut = ', truncated by snapshot_max_bytes' if snap.truncated else ''
            node.get_logger().warn(f'snapshot written: {path} ({len(snap.entries)} messages, '
                                   f'{snap.cause}{cut})')
        for req in [r for r in self._waiting if r.snapshot is snap]:
            req.path, req.error = str(path), error
            req.done.set()
            self._waiting.remove(req)

    def flush(self) -> None:
        """At the stop: a snapshot still collecting its post-event seconds is written with
        what it has (``ewb_snapshot_complete: false``); waiting callers get their answer."""
        pending = self.snapper.pending
        if pending is not None:
            pending.end_ns = min(pending.end_ns, time.time_ns())
            snap = self.snapper.due(pending.end_ns)
            if snap is not None:
                self.write(snap, complete=snap.trigger == 'service')
        for req in self._waiting:
            req.error = 'the recorder stopped'
            req.done.set()

    def values(self) -> dict[str, Any]:
        ring = self.snapper.ring
        return dict(ring_messages=len(ring), ring_bytes=ring.bytes,
                    ring_peak_bytes=ring.peak_bytes, ring_max_bytes=ring.max_bytes,
                    ring_evicted_for_bytes=ring.evicted_for_bytes,
                    snapshots=len(self.snapshots))


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_recorder')
        self.params, self.status, self.common = node_parts(
            self, recorder_specs(), self._ok_message, self._values, check_recorder_values)
        v = self.params.values
        self.cfg: RecorderConfig = self.params.config(RecorderConfig)
        self.loop = TakeLoop(self)
        self.writer: BagWriter | None = None
        self.snaps = SnapshotService(self, self.cfg) if self.cfg.mode == 'snapshot' else None
        if self.snaps is None:
            self.writer = BagWriter(Path(self.cfg.output), v['compression'],
                                    v['chunk_size_bytes'], v['split_size_bytes'],
                                    v['split_duration_s'], v['min_free_bytes'])
        self.failed = False
        self.paused = bool(self.cfg.start_paused)
        self.paused_messages = 0
        self.types: dict[str, str] = {}
        self.stamped: dict[str, bool] = {}
        self.recorded: dict[str, int] = {}
        self.qos_seen: dict[str, list[dict[str, Any]]] = {}
        self.unrecordable: set[str] = set()    # matched topic_regex, type not installed
        self.regex = re.compile(v['topic_regex']) if v['topic_regex'] else None
        if self.regex is None:
            for topic in recorded_topics(v['corners'], v['topics']):
                rel = ifc.relative_topic(topic)
                type_name = ('rosgraph_msgs/msg/Clock' if rel == ifc.CORNER_CLOCK
                             else ifc.EWB_TOPICS[rel])
                self._subscribe(topic, type_name, reader_qos(topic))
        self.create_service(Trigger, '~/pause', self._on_pause)
        self.create_service(Trigger, '~/resume', self._on_resume)
        self.create_service(Trigger, '~/snapshot', self._on_snapshot)
        what = (f'topics matching {v["topic_regex"]!r}' if self.regex
                else f'{len(self.types)} topics')
        where = (f'snapshots of the last {self.cfg.snapshot_s:g} s into {self.cfg.output}'
                 if self.snaps else self.cfg.output)
        self.get_logger().info(f'recording {what} to {where}'
                               f'{" (paused)" if self.paused else ""}')

    # -- subscriptions and the hot path ---------------------------------------------------------
    def _subscribe(self, topic: str, type_name: str, qos: QoSProfile) -> None:
        msg_type = ifc.message_class_of_type(type_name)
        self.types[topic] = type_name
        self.stamped[topic] = _starts_with_stamp(msg_type)
        self.recorded[topic] = 0
        if self.snaps is not None:
            append = self.snaps.snapper.ring.append
            handler = self._storing_handler(
                topic, lambda t, data, log_ns, pub_ns: append(log_ns, pub_ns, t, data))
            if topic == ifc.DIAGNOSTICS:
                handler = self.snaps.diagnostics_handler(handler)
        else:
            assert self.writer is not None
            handler = self._storing_handler(topic, self.writer.write)
        self.loop.subscribe(msg_type, topic, qos, handler)

    def _first_message(self, topic: str) -> None:
        """Once per topic: the publishers' offered QoS, and the bag's channel."""
        self.qos_seen[topic] = [qos_to_dict(info.qos_profile)
                                for info in self.get_publishers_info_by_topic(topic)]
        if self.writer is not None and not self.writer.has_topic(topic):
            self.writer.add_topic(topic, self.types[topic], self.qos_seen[topic])

    def _storing_handler(self, topic: str, store: Callable[[str, bytes, int, int], None]
                         ) -> Callable[[bytes, dict[str, Any]], None]:
        """Every message of ``topic`` to ``store(topic, data, log_ns, publish_ns)``: the log
        time is when DDS received it, the publish time the message's own stamp."""
        recorded = self.recorded
        stamped = self.stamped[topic]
        first = [True]

        def on_message(data: bytes, info: dict[str, Any]) -> None:
            if self.paused:
                self.paused_messages += 1
                return
            if first[0]:
                self._first_message(topic)
                first[0] = False
            now = info.get('received_timestamp') or time.time_ns()
            store(topic, data, now, stamp_of_cdr(data) if stamped else now)
            recorded[topic] += 1
        return on_message

    # -- services (executor thread; the loop thread does the work) ------------------------------
    def _on_pause(self, request: Any, response: Any) -> Any:
        was, self.paused = self.paused, True
        response.success, response.message = True, 'already paused' if was else 'paused'
        if not was:
            self.get_logger().info('recording paused')
        return response

    def _on_resume(self, request: Any, response: Any) -> Any:
        was, self.paused = self.paused, False
        response.success, response.message = True, 'resumed' if was else 'not paused'
        if was:
            self.get_logger().info('recording resumed')
        return response

    def _on_snapshot(self, request: Any, response: Any) -> Any:
        if self.snaps is None:
            response.success = False
            response.message = 'mode is continuous: ~/snapshot needs mode:=snapshot'
            return response
        return self.snaps.on_service(request, response)

    # -- status ---------------------------------------------------------------------------------
    def _ok_message(self) -> str:
        if self.snaps is not None:
            ring = self.snaps.snapper.ring
            return (f'{"paused, " if self.paused else ""}snapshot ring: {len(ring)} messages, '
                    f'{ring.bytes} bytes; {len(self.snaps.snapshots)} snapshots written')
        total = sum(self.recorded.values())
        return f'{"paused: " if self.paused else "recording: "}{total} messages'

    def _values(self) -> dict[str, Any]:
        out: dict[str, Any] = dict(self.recorded)
        out.update(paused=self.paused, paused_messages=self.paused_messages)
        if self.snaps is not None:
            out.update(self.snaps.values())
        return out

    def check_space(self) -> None:
        where = self.writer.path if self.writer is not None else Path(self.cfg.output)
        free = free_bytes(where)
        self.status.counts['free_bytes'] = free
        if free < self.cfg.warn_free_bytes:
            total = sum(self.recorded.values())
            self.status.set_state('space', Level.WARN,
                                  f'{where}: only {free} bytes free ({total} messages '
                                  'recorded)')
        else:
            self.status.resolve_state('space', f'{where}: {free} bytes free again')

    # -- the loop -------------------------------------------------------------------------------
    def run(self) -> None:
        enter_loop(self, self.common, True)
        next_discovery = next_space = time.monotonic()
        failed = True
        try:
            while running():
                now_mono = time.monotonic()
                if self.regex is not None and now_mono >= next_discovery:
                    for topic, type_name, qos in discover(self, self.regex, self.types,
                                                          self.unrecordable):
                        self._subscribe(topic, type_name, qos)
                        self.get_logger().info(f'recording {topic} ({type_name})')
                    next_discovery = now_mono + self.params['discovery_period_s']
                if now_mono >= next_space:
                    self.check_space()
                    next_space = now_mono + STATUS_PERIOD_S
                wait = self.snaps.serve() if self.snaps is not None else 0.1
                self.status.poll_writers()   # ewb-bringup starts a run once we hear every writer
                if self.loop.spin_once(min(wait, 0.05)) and self.params['take_batch_s'] > 0:
                    STOP.wait(self.params['take_batch_s'])
            # Samples DDS holds for us were delivered (their writers saw them acknowledged):
            # they go into the bag before it closes. Bounded, should a writer never pause.
            for _ in range(DRAIN_ROUNDS):
                if not self.loop.spin_once(0.0):
                    break
            failed = False
        except (OSError, BagError) as exc:
            if self.writer is None:
                raise
            self.failed = True
            reason = getattr(exc, 'strerror', None) or str(exc)
            msg = (f'recording to {self.writer.path} failed: {reason}; the completed chunks '
                   f'are on disk, `ewb-bag repair {self.writer.path}` restores the bag')
            self.get_logger().error(msg)
            self.status.publish(Level.ERROR, msg)
            print(f'ewb-recorder: {msg}', file=sys.stderr)
            raise SystemExit(1) from None
        finally:
            if self.writer is not None and not self.failed:
                if self.paused_messages:
                    self.writer.custom_data['ewb_paused_messages'] = str(self.paused_messages)
                self.writer.close()
                self.get_logger().info(f'bag closed: {sum(self.recorded.values())} messages')
            if self.snaps is not None:
                self.snaps.flush()
            if not self.failed:
                self.status.finish(self._stop_message(), failed)

    def _stop_message(self) -> str:
        if self.snaps is not None:
            return f'stopped: {len(self.snaps.snapshots)} snapshots written'
        return f'stopped: {sum(self.recorded.values())} messages recorded'


def main(args: list[str] | None = None) -> None:
    from ewb_runtime.process import run_node_process
    try:
        run_node_process(RecorderNode, args)
    except BagError as exc:
        print(f'ewb-recorder: {exc}', file=sys.stderr)
        sys.exit(1)


if __name__ == '__main__':
    main()
