"""Topics, types, QoS and conversions of the EWB suite (see the README's interface table).

Names are relative, as in every ROS package: a node started with ``-r __ns:=/fl`` publishes
``/fl/ewb/encoder``; with no namespace the names are today's ``/ewb/...``. Only ``/diagnostics``
and ``/clock`` are absolute (they are the graph's, not the corner's).

Scalar signals ride on stamped standard types so that every sample has a time stamp in bags:

=========================== ============================ ======================================
topic (relative)             type                         fields (SI units)
=========================== ============================ ======================================
ewb/encoder                  sensor_msgs/JointState       position[0] motor_angle rad,
                                                          velocity[0] motor_rate rad/s
ewb/clamp_force              geometry_msgs/WrenchStamped  force.z clamp force N, force.x brake
                                                          force mu_p*F_N N (ground truth)
ewb/pad_mu                   geometry_msgs/Vector3Stamped x true pad mu_p (ground truth)
ewb/plant/motor              geometry_msgs/Vector3Stamped x motor current A, y applied voltage V,
                                                          z input energy of the step J
ewb/supply_voltage           geometry_msgs/Vector3Stamped x measured supply voltage V, y current
                                                          limit A (0: none)
ewb/motor_voltage            geometry_msgs/Vector3Stamped x voltage command V, y 1 marks a
                                                          decline (see below)
ewb/clamp_force_demand       geometry_msgs/WrenchStamped  force.z demanded clamp force N
ewb/pad_mu_estimate          geometry_msgs/Vector3Stamped x mu-hat, y q-hat 1/s^2,
                                                          z sliding variable s rad/s
ewb/clamp_force_estimate     geometry_msgs/WrenchStamped  force.z encoder-only F_N-hat N,
                                                          force.x brake force mu-hat*F_N-hat N,
                                                          force.y the demand tracked N
ewb/clock                    rosgraph_msgs/Clock          a corner plant's simulated time
                                                          (lockstep with several corners)
/diagnostics                 diagnostic_msgs/DiagnosticArray
/clock                       rosgraph_msgs/Clock          lockstep: simulated time
=========================== ============================ ======================================

The stamp of a plant sample is the time of that sample; a command or estimate carries the stamp
of the encoder sample it answers, so a bag pairs them exactly. ``header.frame_id`` of the
encoder, command and demand carries the fully qualified name of the node that wrote the sample
(its *source tag*): a reader binds to one writer and drops the samples of any other (rclpy 7.1
does not give the publisher of a sample, so the writer says who it is; a second writer on the
graph is detected by name as well).

A controller answers every encoder sample of its plant: with a command, or with a *decline*
(``vector.y`` = 1, ``x`` = 0) when it has no command to give - it refused the sample (NaN, out
of range, a bad stamp) or holds no valid state. The plant's driver takes a decline for no
command at all (its watchdog runs on, it releases after its timeout); a lockstep plant steps on
it instead of waiting for an answer that will not come. A controller that sends nothing instead
is equally safe; in lockstep the plant then waits ``lockstep_timeout_s`` of wall time.
``ewb/clamp_force_estimate``'s ``force.y`` is the demand the law tracked (after the controller's
stale-demand policy).
"""

from __future__ import annotations

import copy
import importlib
import math
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

# The names are part of this interface (re-exported).
from ewb_msgs_py.names import (ENCODER, CLAMP_FORCE, PAD_MU, PLANT_MOTOR, SUPPLY_VOLTAGE,
                               MOTOR_VOLTAGE, CLAMP_FORCE_DEMAND, PAD_MU_ESTIMATE,
                               CLAMP_FORCE_ESTIMATE, CORNER_CLOCK, DIAGNOSTICS, CLOCK,
                               EWB_TOPICS, CORNER_TOPICS, PLANT_TOPICS, MOTOR_JOINT, PAD_FRAME,
                               CORNERS, MODES, Mode, START_SERVICE, CLEAR_FAILSAFE_SERVICE,
                               topic_in, corner_of_topic, relative_topic, DECLINE_FLAG,
                               is_decline)

__all__ = ['ENCODER', 'CLAMP_FORCE', 'PAD_MU', 'PLANT_MOTOR', 'SUPPLY_VOLTAGE', 'MOTOR_VOLTAGE',
    'CLAMP_FORCE_DEMAND', 'PAD_MU_ESTIMATE', 'CLAMP_FORCE_ESTIMATE', 'CORNER_CLOCK',
    'DIAGNOSTICS', 'CLOCK', 'EWB_TOPICS', 'CORNER_TOPICS', 'PLANT_TOPICS', 'MOTOR_JOINT',
    'PAD_FRAME', 'CORNERS', 'MODES', 'Mode', 'START_SERVICE', 'CLEAR_FAILSAFE_SERVICE',
    'topic_in', 'corner_of_topic', 'relative_topic', 'CONTROL_QOS', 'LATCHED_QOS',
    'DEEP_DEMAND_QOS', 'demand_qos', 'REALTIME_CONTROL_QOS', 'control_qos',
    'DIAGNOSTICS_QOS', 'CLOCK_QOS', 'CLOCK_RELIABLE_QOS', 'CLOCK_PUBLISH_QOS', 'stamp_to_ns',
    'ns_to_stamp', 'stamp_to_s', 'encoder_msg', 'scalar_msg', 'wrench_msg', 'all_finite',
    'DiagnosticArray', 'JointState', 'Vector3Stamped', 'WrenchStamped', 'Clock', 'message_class',
    'message_class_of_type', 'qos_for', 'qos_for_writer', 'DECLINE_FLAG', 'is_decline']

#: The control loop: every sample matters (lockstep depends on it, bags must be complete), so
#: reliable and 5 s deep at 1 kHz: a reliable keep-last writer overwrites what a stalled reader
#: (a recorder starved on a loaded machine) has not acknowledged yet. Transient-local: DDS
#: matching is one-sided, and a reader the writer has not matched yet would lose the first
#: samples; with it a late reader still gets them. A late controller therefore sees old encoder
#: samples: their stamps are validated (too old is refused), and in lockstep the plant ignores
#: answers to any sample but the current one.
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: The control topics in realtime: CONTROL_QOS kept 0.2 s deep at 1 kHz. A writer replays its
#: history to a transient-local reader that joins, and repairs what a stalled reader missed,
#: from its own process - the plant's and the controller's, whose loops then wait for their
#: writers. Measured 2026-12-14, a recorder started 8 s into a 14 s realtime ewb-bringup,
#: three runs each: 5000 deep, 4, 11 and 10 fail-safe releases on a late command, late periods
#: 6.9-11.3 % over the run; 500 deep, 0, 0 and 9; 200 deep, 0, 0 and 1, late periods 1.0-2.3 %
#: (few runs: the choice between 200 and 500 rests on them). The releases left come with the
#: kernel's RT throttling (README, real-time limits). What a realtime loop missed is of no use
#: to it later, so depth only buys a recorder time to be repaired after its own stalls: 0.2 s
#: of the writers' history (this VM stops a process for up to ~140 ms).
REALTIME_CONTROL_QOS = copy.copy(CONTROL_QOS)
REALTIME_CONTROL_QOS.depth = 200


def control_qos(lockstep: bool) -> QoSProfile:
    """The control topics' QoS for the loops' writers and readers in that mode."""
    return CONTROL_QOS if lockstep else REALTIME_CONTROL_QOS


#: Slowly changing inputs (the demand): the newest value is what counts for a late joiner.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: The demand as deep as the control topics (reliable, transient local): what the lockstep
#: demand player writes and the lockstep controller and recorder read. A reliable reader gets
#: back what its transport dropped only from the writer's history, and this VM stops a
#: process for up to ~140 ms (bench/hiccup.py): a stopped recorder's shared-memory port
#: overflows while the lockstep player moves on ~1.6 k samples/s - with 100 kept on either
#: side a lockstep trace held a demand 1.85-2.6 kN off. Realtime players keep LATCHED_QOS (a
#: deeper history slowed the controller's recovery on a lossy link; at 50 Hz 100 samples are
#: 2 s).
DEEP_DEMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=CONTROL_QOS.depth,
                             reliability=LATCHED_QOS.reliability,
                             durability=LATCHED_QOS.durability)


def demand_qos(lockstep: bool) -> QoSProfile:
    """The demand's QoS for a player's writer and a controller's reader in that mode: both
    ends deep in lockstep, where a player publishes its whole lookahead at once."""
    return DEEP_DEMAND_QOS if lockstep else LATCHED_QOS


#: As diagnostic_updater publishes.
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
#: How a /clock reader subscribes (rclcpp's ClockQoS, rclpy's time source): best effort,
#: volatile, so that any clock source - a bag player among them - is matched.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
#: How a lockstep player under a launcher reads /clock: every sample, in order (reliable, deep);
#: only the suite's own (reliable) clock writers match it.
CLOCK_RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.VOLATILE)
#: How the suite's clock writers publish: reliable matches every reader (best-effort readers
#: get best effort); volatile, since an old time is of no use to a late joiner.
CLOCK_PUBLISH_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.VOLATILE)


def message_class_of_type(type_name: str) -> Any:
    """The Python class of ``pkg/msg/Type``; ValueError naming the type if not installed."""
    try:
        pkg, kind, name = type_name.split('/')
        if kind != 'msg':
            raise ValueError
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ValueError, ImportError, AttributeError):
        raise ValueError(f'{type_name!r} is not an installed message type') from None


def message_class(topic: str) -> Any:
    """The message class of an EWB topic, relative or resolved (``/fl/ewb/encoder``)."""
    rel = relative_topic(topic)
    return Clock if rel == CORNER_CLOCK else message_class_of_type(EWB_TOPICS[rel])


def qos_for(topic: str) -> QoSProfile:
    """The QoS every node uses to read an EWB topic (relative or resolved name)."""
    rel = relative_topic(topic)
    if rel == DIAGNOSTICS:
        return DIAGNOSTICS_QOS
    if rel in (CLOCK, CORNER_CLOCK):
        return CLOCK_QOS
    if rel == CLAMP_FORCE_DEMAND:
        return LATCHED_QOS
    return CONTROL_QOS


def qos_for_writer(topic: str) -> QoSProfile:
    """The QoS the suite's writers use on an EWB topic (clocks: reliable, see above)."""
    rel = relative_topic(topic)
    if rel in (CLOCK, CORNER_CLOCK):
        return CLOCK_PUBLISH_QOS
    return qos_for(topic)


def ns_to_stamp(t_ns: int) -> Time:
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def stamp_to_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_to_s(stamp: Any) -> float:
    return stamp_to_ns(stamp) * 1e-9


def encoder_msg(t_ns: int, motor_angle_rad: float, motor_rate_rad_s: float,
                source: str = '') -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = source
    msg.name = [MOTOR_JOINT]
    msg.position = [float(motor_angle_rad)]
    msg.velocity = [float(motor_rate_rad_s)]
    return msg


def scalar_msg(t_ns: int, x: float, y: float = 0.0, z: float = 0.0,
               source: str = '') -> Vector3Stamped:
    msg = Vector3Stamped()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = source
    msg.vector.x, msg.vector.y, msg.vector.z = float(x), float(y), float(z)
    return msg


def wrench_msg(t_ns: int, normal_N: float, tangential_N: float = 0.0,
               source: str = PAD_FRAME) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = source
    msg.wrench.force.z = float(normal_N)
    msg.wrench.force.x = float(tangential_N)
    return msg


def all_finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)
