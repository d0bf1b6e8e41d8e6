"""Recorder node (``ewb-recorder``; ``ros2 run ewb_recorder recorder``).

Records every EWB topic (or the ``topics`` parameter) into a rosbag2-layout MCAP bag at
``output``: serialized messages as they arrive (never deserialized), receive time as log time,
header stamp as publish time, the offered QoS of the publishers in the metadata. A channel is
registered when its topic's first message arrives, so publishers that appear later are recorded.
SIGINT/SIGTERM close the bag properly; a write error (a full disk) is reported and ends the
process with exit code 1 - never a silent stop.
"""

from __future__ import annotations

import sys
import time

import rclpy
from rclpy.node import Node

from ewb_msgs_py import interface as ifc
from ewb_msgs_py.runtime import (ERROR, ParamSpec, TakeLoop, declare_parameters,
                                 diagnostic_array, request_realtime_priority,
                                 run_node_process, running)
from ewb_recorder.bag import BagError, BagWriter, qos_to_dict, stamp_of_cdr

PARAMS = (
    ParamSpec('output', '', 'Bag directory to create (must not exist).', read_only=True),
    ParamSpec('topics', ','.join(ifc.EWB_TOPICS), 'Comma-separated topics to record.',
              read_only=True),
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
)


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_recorder')
        self.values = declare_parameters(self, PARAMS, self._validate)
        self.topics = [t.strip() for t in self.values['topics'].split(',') if t.strip()]
        self.writer = BagWriter(self.values['output'], self.values['compression'],
                                self.values['chunk_size_bytes'],
                                self.values['split_size_bytes'],
                                self.values['split_duration_s'])
        self.failed = False
        self.io = rclpy.create_node('ewb_recorder_io', context=self.context,
                                    start_parameter_services=False)
        subs = [self.io.create_subscription(ifc.message_class(topic), topic, lambda _: None,
                                            ifc.qos_for(topic))
                for topic in self.topics]
        self.loop = TakeLoop(self.io, subs, raw=True)
        self.counts = {t: 0 for t in self.topics}
        self.pub_diag = self.create_publisher(ifc.DiagnosticArray, ifc.DIAGNOSTICS,
                                              ifc.DIAGNOSTICS_QOS)
        self.get_logger().info(f'recording {len(self.topics)} topics to {self.values["output"]}')

    def _validate(self, v: dict) -> None:
        if not v['output']:
            raise ValueError("output='': a bag directory is required")
        for topic in (t.strip() for t in v['topics'].split(',') if t.strip()):
            if topic not in ifc.EWB_TOPICS:
                raise ValueError(f'topics: {topic!r} is not an EWB topic')

    def offered_qos(self, topic: str) -> list:
        return [qos_to_dict(info.qos_profile)
                for info in self.io.get_publishers_info_by_topic(topic)]

    def run(self) -> None:
        request_realtime_priority(self, self.values['realtime_priority'])
        try:
            while running():
                taken = self.loop.take(0.1)
                now = time.time_ns()
                for index, data in taken:
                    topic = self.topics[index]
                    if not self.writer.has_topic(topic):
                        self.writer.add_topic(topic, ifc.EWB_TOPICS[topic],
                                              self.offered_qos(topic))
                    self.writer.write(topic, data, now, stamp_of_cdr(data))
                    self.counts[topic] += 1
        except (OSError, BagError) as exc:
            self.failed = True
            msg = f'recording to {self.values["output"]} failed: {exc}'
            self.get_logger().error(msg)
            self.pub_diag.publish(diagnostic_array(self.get_clock().now().to_msg(),
                                                   'ewb_recorder', 'ewb_corner_module', ERROR,
                                                   msg, self.counts))
            raise SystemExit(1)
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
