"""Recorder node (``ewb-recorder``; ``ros2 run ewb_recorder recorder``).

Records every EWB topic (or the ``topics`` list, or every topic whose name matches
``topic_regex``) into a rosbag2-layout MCAP bag at ``output``: serialized messages as they arrive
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

import re
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ewb_msgs_py import interface as ifc
from ewb_msgs_py.runtime import (ERROR, OK, WARN, ParamSpec, TakeLoop, declare_parameters,
                                 diagnostic_array, request_realtime_priority,
                                 run_node_process, running)
from ewb_recorder.bag import (BagError, BagWriter, free_bytes, message_definition, qos_to_dict,
                              stamp_of_cdr)

PARAMS = (
    ParamSpec('output', '', 'Bag directory to create (must not exist).', read_only=True),
    ParamSpec('topics', ','.join(ifc.EWB_TOPICS), 'Comma-separated EWB topics to record.',
              read_only=True),
    ParamSpec('topic_regex', '', 'If set, record every topic whose name matches this regular '
              'expression (re.search), of any installed type, instead of `topics`.',
              read_only=True),
    ParamSpec('discovery_period_s', 0.5, 'How often the graph is searched for new topics that '
              'match topic_regex, s.', read_only=True, range=(0.05, 60.0)),
    ParamSpec('compression', 'zstd', 'Chunk compression.', read_only=True,
              choices=('zstd', 'lz4', 'none')),
    ParamSpec('chunk_size_bytes', 262144, 'MCAP chunk size; at most this much is lost when the '
              'recorder is killed.', read_only=True, range=(1024, 64 * 1024 * 1024)),
    ParamSpec('realtime_priority', 0, 'SCHED_FIFO priority of the writing thread (0: normal '
              'scheduling); keeps a 1 kHz recording lossless on a loaded machine.',
              read_only=True, range=(0, 99)),
    ParamSpec('split_size_bytes', 0, 'Start a new file past this size (0: never).',
              read_only=True, range=(0, 2 ** 40)),
    ParamSpec('split_duration_s', 0.0, 'Start a new file after this much time (0: never).',
              read_only=True, range=(0.0, 1.0e6)),
    ParamSpec('min_free_bytes', 1 << 20, 'Refuse to start with less free space than this.',
              read_only=True, range=(0, 2 ** 50)),
    ParamSpec('warn_free_bytes', 64 << 20, 'WARN on /diagnostics below this much free space.',
              read_only=True, range=(0, 2 ** 50)),
)

#: Diagnostics period, s.
STATUS_PERIOD_S = 1.0
#: History kept per discovered topic between two takes (the EWB topics use their own QoS).
DISCOVERED_DEPTH = 1000


def _starts_with_stamp(msg_type) -> bool:
    """Whether the CDR of this type begins with a time stamp (a Header or a Time first)."""
    fields = list(msg_type.get_fields_and_field_types().values())
    return bool(fields) and fields[0] in ('std_msgs/Header', 'builtin_interfaces/Time')


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_recorder')
        self.values = declare_parameters(self, PARAMS, self._validate)
        v = self.values
        self.writer = BagWriter(v['output'], v['compression'], v['chunk_size_bytes'],
                                v['split_size_bytes'], v['split_duration_s'],
                                v['min_free_bytes'])
        self.failed = False
        self.io = rclpy.create_node('ewb_recorder_io', context=self.context,
                                    start_parameter_services=False)
        self.loop = TakeLoop(self.io, [], raw=True)
        self.topics: list[str] = []           # by subscription index
        self.types: dict[str, str] = {}
        self.stamped: dict[str, bool] = {}
        self.counts: dict[str, int] = {}
        self.unrecordable: set[str] = set()    # matched topic_regex, type not installed
        self.regex = re.compile(v['topic_regex']) if v['topic_regex'] else None
        if self.regex is None:
            for topic in (t.strip() for t in v['topics'].split(',') if t.strip()):
                self._subscribe(topic, ifc.EWB_TOPICS[topic], ifc.qos_for(topic))
        self.pub_diag = self.create_publisher(ifc.DiagnosticArray, ifc.DIAGNOSTICS,
                                              ifc.DIAGNOSTICS_QOS)
        what = (f'topics matching {v["topic_regex"]!r}' if self.regex
                else f'{len(self.topics)} topics')
        self.get_logger().info(f'recording {what} to {v["output"]}')

    def _validate(self, v: dict) -> None:
        if not v['output']:
            raise ValueError("output='': a bag directory is required")
        for topic in (t.strip() for t in v['topics'].split(',') if t.strip()):
            if topic not in ifc.EWB_TOPICS:
                raise ValueError(f'topics: {topic!r} is not an EWB topic (use topic_regex '
                                 'for others)')
        if v['topic_regex']:
            try:
                re.compile(v['topic_regex'])
            except re.error as exc:
                raise ValueError(f'topic_regex={v["topic_regex"]!r}: {exc}') from None

    def _subscribe(self, topic: str, type_name: str, qos: QoSProfile) -> None:
        msg_type = ifc.message_class_of_type(type_name)
        self.loop.add(self.io.create_subscription(msg_type, topic, lambda _: None, qos))
        self.topics.append(topic)
        self.types[topic] = type_name
        self.stamped[topic] = _starts_with_stamp(msg_type)
        self.counts[topic] = 0

    def discover(self) -> None:
        """Subscribe to topics matching ``topic_regex`` that have appeared since the last call."""
        for topic, types in self.io.get_topic_names_and_types():
            if (topic in self.types or topic in self.unrecordable or len(types) != 1
                    or not self.regex.search(topic)):
                continue
            offered = [info.qos_profile for info in self.io.get_publishers_info_by_topic(topic)]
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

    def offered_qos(self, topic: str) -> list:
        return [qos_to_dict(info.qos_profile)
                for info in self.io.get_publishers_info_by_topic(topic)]

    def publish_status(self, level, message: str, free: int | None = None) -> None:
        values = dict(self.counts)
        if free is not None:
            values['free_bytes'] = free
        self.pub_diag.publish(diagnostic_array(self.get_clock().now().to_msg(), 'ewb_recorder',
                                               'ewb_corner_module', level, message, values))

    def status(self) -> None:
        free = free_bytes(self.writer.path)
        total = sum(self.counts.values())
        if free < self.values['warn_free_bytes']:
            msg = f'{self.writer.path}: only {free} bytes free ({total} messages recorded)'
            self.get_logger().warn(msg, throttle_duration_sec=10.0)
            self.publish_status(WARN, msg, free)
        else:
            self.publish_status(OK, f'recording: {total} messages', free)

    def run(self) -> None:
        request_realtime_priority(self, self.values['realtime_priority'])
        next_discovery = next_status = time.monotonic()
        try:
            while running():
                now_mono = time.monotonic()
                if self.regex is not None and now_mono >= next_discovery:
                    self.discover()
                    next_discovery = now_mono + self.values['discovery_period_s']
                if now_mono >= next_status:
                    self.status()
                    next_status = now_mono + STATUS_PERIOD_S
                taken = self.loop.take(0.1)
                now = time.time_ns()
                for index, data in taken:
                    topic = self.topics[index]
                    if not self.writer.has_topic(topic):
                        self.writer.add_topic(topic, self.types[topic], self.offered_qos(topic))
                    stamp = stamp_of_cdr(data) if self.stamped[topic] else now
                    self.writer.write(topic, data, now, stamp)
                    self.counts[topic] += 1
        except (OSError, BagError) as exc:
            self.failed = True
            reason = getattr(exc, 'strerror', None) or str(exc)
            msg = (f'recording to {self.writer.path} failed: {reason}; the completed chunks '
                   f'are on disk, `ewb-bag repair {self.writer.path}` restores the bag')
            self.get_logger().error(msg)
            self.publish_status(ERROR, msg)
            print(f'ewb-recorder: {msg}', file=sys.stderr)
            raise SystemExit(1) from None
        finally:
            if not self.failed:
                self.writer.close()
                self.get_logger().info(f'bag closed: {sum(self.counts.values())} messages')


def main(args=None) -> None:
    try:
        run_node_process(RecorderNode, args)
    except BagError as exc:
        print(f'ewb-recorder: {exc}', file=sys.stderr)
        sys.exit(1)


if __name__ == '__main__':
    main()
