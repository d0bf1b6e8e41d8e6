"""Names of the EWB interface: topics, their types, corners, modes (plain Python, no rclpy).

See :mod:`ewb_msgs_py.interface` for the table of fields, the QoS and the conversions.
"""

from __future__ import annotations

from typing import Literal

__all__ = [
    'ENCODER', 'CLAMP_FORCE', 'PAD_MU', 'PLANT_MOTOR', 'SUPPLY_VOLTAGE', 'MOTOR_VOLTAGE',
    'CLAMP_FORCE_DEMAND', 'PAD_MU_ESTIMATE', 'CLAMP_FORCE_ESTIMATE', 'CORNER_CLOCK',
    'DIAGNOSTICS', 'CLOCK', 'EWB_TOPICS', 'CORNER_TOPICS', 'PLANT_TOPICS', 'MOTOR_JOINT',
    'PAD_FRAME', 'CORNERS', 'MODES', 'Mode', 'START_SERVICE', 'CLEAR_FAILSAFE_SERVICE',
    'topic_in', 'corner_of_topic', 'relative_topic', 'DECLINE_FLAG', 'is_decline',
    'ODOMETRY', 'ACCELERATION', 'WHEEL_SPEED', 'WHEEL_STATE', 'ABS_REFERENCE', 'TYRE',
    'ABS_STATE', 'VEHICLE_TOPICS', 'VEHICLE_CORNER_TOPICS', 'WHEEL_JOINTS', 'GRAPH_TOPICS',
]

#: ``vector.y`` of a *decline* on ``ewb/motor_voltage``: the controller answers an encoder sample
#: without a command (it refused the sample, or holds no valid state). The driver takes it for
#: no command; a lockstep plant steps on it.
DECLINE_FLAG = 1.0


def is_decline(y: float) -> bool:
    """Whether a command sample's ``vector.y`` marks a decline."""
    return y == DECLINE_FLAG

ENCODER = 'ewb/encoder'
CLAMP_FORCE = 'ewb/clamp_force'
PAD_MU = 'ewb/pad_mu'
PLANT_MOTOR = 'ewb/plant/motor'
SUPPLY_VOLTAGE = 'ewb/supply_voltage'
MOTOR_VOLTAGE = 'ewb/motor_voltage'
CLAMP_FORCE_DEMAND = 'ewb/clamp_force_demand'
PAD_MU_ESTIMATE = 'ewb/pad_mu_estimate'
CLAMP_FORCE_ESTIMATE = 'ewb/clamp_force_estimate'
CORNER_CLOCK = 'ewb/clock'
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'
#: Services of the plant node (private names): start the run when ``autostart`` is false;
#: leave a latched fail-safe.
START_SERVICE = '~/start'
CLEAR_FAILSAFE_SERVICE = '~/clear_failsafe'

#: The four corner modules of a car, as namespaces.
CORNERS = ('fl', 'fr', 'rl', 'rr')
#: Run modes of the nodes: deterministic lockstep (sim time) or a wall-clock schedule.
MODES = ('lockstep', 'realtime')
Mode = Literal['lockstep', 'realtime']

#: Every per-corner topic with its type name (``pkg/msg/Type``), for the recorder and tools.
CORNER_TOPICS: dict[str, str] = {
    ENCODER: 'sensor_msgs/msg/JointState',
    CLAMP_FORCE: 'geometry_msgs/msg/WrenchStamped',
    PAD_MU: 'geometry_msgs/msg/Vector3Stamped',
    PLANT_MOTOR: 'geometry_msgs/msg/Vector3Stamped',
    SUPPLY_VOLTAGE: 'geometry_msgs/msg/Vector3Stamped',
    MOTOR_VOLTAGE: 'geometry_msgs/msg/Vector3Stamped',
    CLAMP_FORCE_DEMAND: 'geometry_msgs/msg/WrenchStamped',
    PAD_MU_ESTIMATE: 'geometry_msgs/msg/Vector3Stamped',
    CLAMP_FORCE_ESTIMATE: 'geometry_msgs/msg/WrenchStamped',
}
#: The plant's outputs every period (the supply topic only with a supply model).
PLANT_TOPICS = (ENCODER, CLAMP_FORCE, PAD_MU, PLANT_MOTOR)
#: The car's topics (``ewb-vehicle`` and ``ewb-abs``), graph-wide: the vehicle's ground truth
#: (odometry: pose.position.x the distance travelled m, twist.linear.x the speed m/s;
#: acceleration: accel.linear.x m/s^2), the wheel-speed sensors' readings (velocity rad/s, per
#: WHEEL_JOINTS: what the ABS reads) and the wheels' true state (position angle rad, velocity
#: rad/s, effort the brake torque N m held over the period that starts at the stamp), and the
#: ABS's reference (x vehicle speed m/s, y deceleration m/s^2, both estimated from the wheel
#: speeds; z the pedal's front clamp-force demand N).
ODOMETRY = '/vehicle/odometry'
ACCELERATION = '/vehicle/acceleration'
WHEEL_SPEED = '/vehicle/wheel_speed'
WHEEL_STATE = '/vehicle/wheel_state'
ABS_REFERENCE = '/vehicle/abs_reference'
#: Per corner (relative, in the corner's namespace): the tyre's ground truth (x slip, y
#: longitudinal force N, braking positive, z normal load N) and the ABS's view of the wheel
#: (x estimated slip, y phase code: ewb_vehicle.run.PHASES).
TYRE = 'vehicle/tyre'
ABS_STATE = 'vehicle/abs'
WHEEL_JOINTS = ('wheel_fl', 'wheel_fr', 'wheel_rl', 'wheel_rr')
VEHICLE_TOPICS: dict[str, str] = {
    ODOMETRY: 'nav_msgs/msg/Odometry',
    ACCELERATION: 'geometry_msgs/msg/AccelStamped',
    WHEEL_SPEED: 'sensor_msgs/msg/JointState',
    WHEEL_STATE: 'sensor_msgs/msg/JointState',
    ABS_REFERENCE: 'geometry_msgs/msg/Vector3Stamped',
}
VEHICLE_CORNER_TOPICS: dict[str, str] = {
    TYRE: 'geometry_msgs/msg/Vector3Stamped',
    ABS_STATE: 'geometry_msgs/msg/Vector3Stamped',
}
#: Topics that are the graph's, not a corner's (absolute names).
GRAPH_TOPICS = (DIAGNOSTICS, CLOCK, *VEHICLE_TOPICS)
#: Every EWB topic of one corner plus the graph-wide ones.
EWB_TOPICS: dict[str, str] = {
    **CORNER_TOPICS,
    **VEHICLE_CORNER_TOPICS,
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    CLOCK: 'rosgraph_msgs/msg/Clock',
    **VEHICLE_TOPICS,
}

MOTOR_JOINT = 'ewb_motor'
PAD_FRAME = 'ewb_pad'


def _corner_part(topic: str) -> int:
    """Where the relative part of a corner topic begins (-1: nowhere)."""
    i = topic.find('ewb/')
    return i if i >= 0 else topic.find('vehicle/')


def relative_topic(topic: str) -> str:
    """The suite's relative name of a (possibly namespaced) EWB topic: ``/fl/ewb/x`` -> ``ewb/x``.

    Graph-wide topics are returned as they are; anything else raises ``KeyError``.
    """
    if topic in GRAPH_TOPICS:
        return topic
    i = _corner_part(topic)
    rel = topic[i:] if i >= 0 else topic
    if rel not in CORNER_TOPICS and rel not in VEHICLE_CORNER_TOPICS and rel != CORNER_CLOCK:
        raise KeyError(topic)
    return rel


def corner_of_topic(topic: str) -> str:
    """The namespace part of a corner topic without slashes: ``/fl/ewb/encoder`` -> ``fl``."""
    if topic in GRAPH_TOPICS:
        return ''
    i = _corner_part(topic)
    return topic[:i].strip('/') if i > 0 else ''


def topic_in(namespace: str, topic: str) -> str:
    """The resolved name of a relative topic in ``namespace`` (``'fl'``, ``'/fl'`` or ``''``)."""
    if topic.startswith('/'):
        return topic
    ns = namespace.strip('/')
    return f'/{ns}/{topic}' if ns else f'/{topic}'
