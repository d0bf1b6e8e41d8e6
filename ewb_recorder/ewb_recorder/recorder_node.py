"""Recorder node (``ewb-recorder``; ``ros2 run ewb_recorder recorder``).

Records every EWB topic of every corner in ``corners`` (or the ``topics`` list, or every topic
whose name matches ``topic_regex``) into one rosbag2-layout MCAP bag at ``output``: serialized messages as they arrive
(never deserialized), receive time as log time, header stamp as publish time, the offered QoS of
the publishers in the metadata. A channel is registered when its topic's first message arrives,
so publishers that appear later are recorded; with ``topic_regex`` the graph is also searched
for new matching topics every ``discovery_period_s``.

Disk space: the node refuses to start with less than ``min_free_bytes`` free, reports WARN on
/diagnostics below ``warn_free_bytes``, and a write error (a full disk) is an ERROR on
/diagnostics naming the bag, then exit code 1 - never a silent stop. What is already on disk
stays there: every completed chunk was fsynced, and ``ewb-bag repair`` rebuilds the summary and
``metadata.yaml`` from it.
"""

from __future__ import annotations

import dataclasses
import re
import sys
import time
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ewb_msgs_py import interface as ifc
from ewb_recorder.bag import (BagError, BagWriter, free_bytes, message_definition, qos_to_dict,
                              stamp_of_cdr)
from ewb_runtime.node import EwbNode, Level
from ewb_runtime.parameters import config_from_values, param, specs_of
from ewb_runtime.process import running
from ewb_runtime.realtime import quiet_gc, request_realtime_priority

__all__ = ['RecorderConfig', 'RecorderNode', 'main']

#: Diagnostics period, s.
STATUS_PERIOD_S = 1.0
#: History kept per discovered topic between two takes (the EWB topics use their own QoS).
DISCOVERED_DEPTH = 1000
_DEFAULT_TOPICS = ','.join([*ifc.CORNER_TOPICS, ifc.DIAGNOSTICS, ifc.CLOCK])


@dataclasses.dataclass(frozen=True)
class RecorderConfig:
    output: str = dataclasses.field(default='', metadata=param(
        'Bag directory to create (must not exist).'))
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
        'Start a new file past this size (0: never).', range=(0, 2 ** 40)))
    split_duration_s: float = dataclasses.field(default=0.0, metadata=param(
        'Start a new file after this much time (0: never).', range=(0.0, 1.0e6)))
    min_free_bytes: int = dataclasses.field(default=1 << 20, metadata=param(
        'Refuse to start with less free space than this.', range=(0, 2 ** 50)))
    warn_free_bytes: int = dataclasses.field(default=64 << 20, metadata=param(
        'WARN on /diagnostics below this much free space.', range=(0, 2 ** 50)))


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


class RecorderNode(EwbNode):
    def __init__(self) -> None:
        super().__init__('ewb_recorder', specs_of(RecorderConfig))
        v = self.values
        self.cfg: RecorderConfig = config_from_values(RecorderConfig, v)
        self.writer = BagWriter(v['output'], v['compression'], v['chunk_size_bytes'],
                                v['split_size_bytes'], v['split_duration_s'],
                                v['min_free_bytes'])
        self.failed = False
        self.types: dict[str, str] = {}
        self.stamped: dict[str, bool] = {}
        self.recorded: dict[str, int] = {}
        self.unrecordable: set[str] = set()    # matched topic_regex, type not installed
        self.regex = re.compile(v['topic_regex']) if v['topic_regex'] else None
        if self.regex is None:
            for topic in recorded_topics(v['corners'], v['topics']):
                rel = ifc.relative_topic(topic)
                type_name = ('rosgraph_msgs/msg/Clock' if rel == ifc.CORNER_CLOCK
                             else ifc.EWB_TOPICS[rel])
                self._subscribe(topic, type_name, ifc.qos_for(topic))
        what = (f'topics matching {v["topic_regex"]!r}' if self.regex
                else f'{len(self.types)} topics')
        self.get_logger().info(f'recording {what} to {v["output"]}')

    def validate(self, v: dict[str, Any]) -> None:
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

    def _subscribe(self, topic: str, type_name: str, qos: QoSProfile) -> None:
        msg_type = ifc.message_class_of_type(type_name)
        self.types[topic] = type_name
        self.stamped[topic] = _starts_with_stamp(msg_type)
        self.recorded[topic] = 0
        self.subscribe_hot(msg_type, topic, qos,
                           lambda data, info, topic=topic: self.on_message(topic, data, info))

    def on_message(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        if not self.writer.has_topic(topic):
            self.writer.add_topic(topic, self.types[topic], self.offered_qos(topic))
        # Log time: when DDS received it; publish time: the message's own stamp.
        now = info.get('received_timestamp') or time.time_ns()
        self.writer.write(topic, data, now, stamp_of_cdr(data) if self.stamped[topic] else now)
        self.recorded[topic] += 1

    def discover(self) -> None:
        """Subscribe to topics matching ``topic_regex`` that have appeared since the last call."""
        assert self.regex is not None
        for topic, types in self.get_topic_names_and_types():
            if (topic in self.types or topic in self.unrecordable or len(types) != 1
                    or not self.regex.search(topic)):
                continue
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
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
                self._subscribe(topic, types[0], qos)
            except (ValueError, BagError) as exc:
                self.get_logger().warn(f'not recording {topic}: {exc}')
                self.unrecordable.add(topic)
                continue
            self.get_logger().info(f'recording {topic} ({types[0]})')

    def offered_qos(self, topic: str) -> list[dict[str, Any]]:
        return [qos_to_dict(info.qos_profile)
                for info in self.get_publishers_info_by_topic(topic)]

    def ok_message(self) -> str:
        return f'recording: {sum(self.recorded.values())} messages'

    def status_values(self) -> dict[str, Any]:
        return dict(self.recorded)

    def check_space(self) -> None:
        free = free_bytes(self.writer.path)
        self.counts['free_bytes'] = free
        if free < self.values['warn_free_bytes']:
            total = sum(self.recorded.values())
            self.set_state('space', Level.WARN,
                           f'{self.writer.path}: only {free} bytes free ({total} messages '
                           'recorded)')
        else:
            self.resolve_state('space', f'{self.writer.path}: {free} bytes free again')

    def serve(self) -> None:
        request_realtime_priority(self.get_logger(), self.values['realtime_priority'])
        quiet_gc()
        next_discovery = next_space = time.monotonic()
        try:
            while running():
                now_mono = time.monotonic()
                if self.regex is not None and now_mono >= next_discovery:
                    self.discover()
                    next_discovery = now_mono + self.values['discovery_period_s']
                if now_mono >= next_space:
                    self.check_space()
                    next_space = now_mono + STATUS_PERIOD_S
                self.loop.spin_once(0.1)
        except (OSError, BagError) as exc:
            self.failed = True
            reason = getattr(exc, 'strerror', None) or str(exc)
            msg = (f'recording to {self.writer.path} failed: {reason}; the completed chunks '
                   f'are on disk, `ewb-bag repair {self.writer.path}` restores the bag')
            self.get_logger().error(msg)
            self.publish_status(Level.ERROR, msg)
            print(f'ewb-recorder: {msg}', file=sys.stderr)
            raise SystemExit(1) from None
        finally:
            if not self.failed:
                # Whatever was delivered before the stop belongs in the bag.
                for _ in range(10000):
                    if self.loop.spin_once(0.0) == 0:
                        break
                self.writer.close()
                self.get_logger().info(f'bag closed: {sum(self.recorded.values())} messages')

    def stop_message(self) -> str:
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
