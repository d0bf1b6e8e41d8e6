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
#: Every EWB topic of one corner plus the graph-wide ones.
EWB_TOPICS: dict[str, str] = {
    **CORNER_TOPICS,
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    CLOCK: 'rosgraph_msgs/msg/Clock',
}

MOTOR_JOINT = 'ewb_motor'
PAD_FRAME = 'ewb_pad'


def relative_topic(topic: str) -> str:
    """The suite's relative name of a (possibly namespaced) EWB topic: ``/fl/ewb/x`` -> ``ewb/x``.

    Graph-wide topics are returned as they are; anything else raises ``KeyError``.
    """
    if topic in (DIAGNOSTICS, CLOCK):
        return topic
    i = topic.find('ewb/')
    rel = topic[i:] if i >= 0 else topic
    if rel not in CORNER_TOPICS and rel != CORNER_CLOCK:
        raise KeyError(topic)
    return rel



def corner_of_topic(topic: str) -> str:
    """The namespace part of a corner topic without slashes: ``/fl/ewb/encoder`` -> ``fl``."""
    i = topic.find('ewb/')
    return topic[:i].strip('/') if i > 0 else ''



def topic_in(namespace: str, topic: str) -> str:
    """The resolved name of a relative topic in ``namespace`` (``'fl'``, ``'/fl'`` or ``''``)."""
    if topic.startswith('/'):
        return topic
    ns = namespace.strip('/')
    return f'/{ns}/{topic}' if ns else f'/{topic}'
