"""Topics, types, QoS and conversions of the EWB suite (see the README's interface table).

Scalar signals ride on stamped standard types so that every sample has a time stamp in bags:

=========================== ============================ ======================================
topic                        type                         fields (SI units)
=========================== ============================ ======================================
/ewb/encoder                 sensor_msgs/JointState       position[0] motor_angle rad,
                                                          velocity[0] motor_rate rad/s
/ewb/clamp_force             geometry_msgs/WrenchStamped  force.z clamp force N, force.x brake
                                                          force mu_p*F_N N (ground truth)
/ewb/pad_mu                  geometry_msgs/Vector3Stamped x true pad mu_p (ground truth)
/ewb/plant/motor             geometry_msgs/Vector3Stamped x motor current A, y applied voltage V,
                                                          z input energy of the step J
/ewb/motor_voltage           geometry_msgs/Vector3Stamped x voltage command V
/ewb/clamp_force_demand      geometry_msgs/WrenchStamped  force.z demanded clamp force N
/ewb/pad_mu_estimate         geometry_msgs/Vector3Stamped x mu-hat, y q-hat 1/s^2,
                                                          z sliding variable s rad/s
/ewb/clamp_force_estimate    geometry_msgs/WrenchStamped  force.z encoder-only F_N-hat N,
                                                          force.x brake force mu-hat*F_N-hat N
/diagnostics                 diagnostic_msgs/DiagnosticArray
/clock                       rosgraph_msgs/Clock          lockstep mode only
=========================== ============================ ======================================

The stamp of a plant sample is the time of that sample; a command or estimate carries the stamp
of the encoder sample it answers, so a bag pairs them exactly.
"""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

__all__ = [
    'ENCODER', 'CLAMP_FORCE', 'PAD_MU', 'PLANT_MOTOR', 'MOTOR_VOLTAGE', 'CLAMP_FORCE_DEMAND',
    'PAD_MU_ESTIMATE', 'CLAMP_FORCE_ESTIMATE', 'DIAGNOSTICS', 'CLOCK', 'EWB_TOPICS',
    'CONTROL_QOS', 'LATCHED_QOS', 'DIAGNOSTICS_QOS', 'MOTOR_JOINT', 'PAD_FRAME',
    'stamp_to_ns', 'ns_to_stamp', 'stamp_to_s', 'encoder_msg', 'scalar_msg', 'wrench_msg',
    'all_finite', 'PLANT_START_SERVICE', 'DiagnosticArray', 'JointState', 'Vector3Stamped',
    'WrenchStamped', 'message_class', 'message_class_of_type', 'qos_for',
]

ENCODER = '/ewb/encoder'
CLAMP_FORCE = '/ewb/clamp_force'
PAD_MU = '/ewb/pad_mu'
PLANT_MOTOR = '/ewb/plant/motor'
MOTOR_VOLTAGE = '/ewb/motor_voltage'
CLAMP_FORCE_DEMAND = '/ewb/clamp_force_demand'
PAD_MU_ESTIMATE = '/ewb/pad_mu_estimate'
CLAMP_FORCE_ESTIMATE = '/ewb/clamp_force_estimate'
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'
#: Service of the plant node that starts the simulation when ``autostart`` is false.
PLANT_START_SERVICE = '/ewb_plant/start'

#: Every EWB topic with its type name (``pkg/msg/Type``), for the recorder and tools.
EWB_TOPICS = {
    ENCODER: 'sensor_msgs/msg/JointState',
    CLAMP_FORCE: 'geometry_msgs/msg/WrenchStamped',
    PAD_MU: 'geometry_msgs/msg/Vector3Stamped',
    PLANT_MOTOR: 'geometry_msgs/msg/Vector3Stamped',
    MOTOR_VOLTAGE: 'geometry_msgs/msg/Vector3Stamped',
    CLAMP_FORCE_DEMAND: 'geometry_msgs/msg/WrenchStamped',
    PAD_MU_ESTIMATE: 'geometry_msgs/msg/Vector3Stamped',
    CLAMP_FORCE_ESTIMATE: 'geometry_msgs/msg/WrenchStamped',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    CLOCK: 'rosgraph_msgs/msg/Clock',
}

MOTOR_JOINT = 'ewb_motor'
PAD_FRAME = 'ewb_pad'

#: The control loop: every sample matters (lockstep depends on it, bags must be complete), so
#: reliable and 5 s deep at 1 kHz: a reliable keep-last writer overwrites what a stalled reader
#: (a recorder starved on a loaded machine) has not acknowledged yet. Transient-local: DDS
#: matching is one-sided, and a reader the writer has not matched yet would lose the first
#: samples; with it a late reader still gets them. A late controller therefore sees old encoder
#: samples: in realtime it answers only the newest, in lockstep the plant ignores answers to any
#: sample but the current one.
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Slowly changing inputs (the demand): the newest value is what counts for a late joiner.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: As diagnostic_updater publishes.
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)


def message_class(topic: str):
    """The message class of an EWB topic (from :data:`EWB_TOPICS`)."""
    return message_class_of_type(EWB_TOPICS[topic])


def message_class_of_type(type_name: str):
    """The Python class of ``pkg/msg/Type``; ValueError naming the type if not installed."""
    import importlib
    try:
        pkg, kind, name = type_name.split('/')
        if kind != 'msg':
            raise ValueError
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ValueError, ImportError, AttributeError):
        raise ValueError(f'{type_name!r} is not an installed message type') from None


def qos_for(topic: str) -> QoSProfile:
    """The QoS every node uses on an EWB topic."""
    if topic == DIAGNOSTICS:
        return DIAGNOSTICS_QOS
    if topic == CLAMP_FORCE_DEMAND:
        return LATCHED_QOS
    return CONTROL_QOS


def ns_to_stamp(t_ns: int) -> Time:
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_to_s(stamp: Time) -> float:
    return stamp_to_ns(stamp) * 1e-9


def encoder_msg(t_ns: int, motor_angle_rad: float, motor_rate_rad_s: float) -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = ''
    msg.name = [MOTOR_JOINT]
    msg.position = [float(motor_angle_rad)]
    msg.velocity = [float(motor_rate_rad_s)]
    return msg


def scalar_msg(t_ns: int, x: float, y: float = 0.0, z: float = 0.0) -> Vector3Stamped:
    msg = Vector3Stamped()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.vector.x, msg.vector.y, msg.vector.z = float(x), float(y), float(z)
    return msg


def wrench_msg(t_ns: int, normal_N: float, tangential_N: float = 0.0) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = PAD_FRAME
    msg.wrench.force.z = float(normal_N)
    msg.wrench.force.x = float(tangential_N)
    return msg


def all_finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)
