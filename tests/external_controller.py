"""A brake controller from outside the suite: plain rclpy and the topic contract, nothing else.

It is what a user writes to drive the EWB corner from their own node (here Python; any
language with a ROS 2 client works the same). The contract it relies on:

* ``ewb/encoder`` (sensor_msgs/JointState): ``position[0]`` motor angle in rad,
  ``velocity[0]`` its rate in rad/s, ``header.stamp`` the sample's time. A sample without a
  position is the plant's end-of-run marker.
* ``ewb/clamp_force_demand`` (geometry_msgs/WrenchStamped): ``wrench.force.z`` in N, in force
  from its ``header.stamp`` on.
* The answer, on ``ewb/motor_voltage`` (geometry_msgs/Vector3Stamped): ``vector.x`` in V,
  ``header.stamp`` the stamp of the encoder sample it answers, ``header.frame_id`` this node's
  fully qualified name. One answer per sample.
* QoS: reliable and transient-local, 5000 deep, on all three.
* A node that serves run after run (``ewb-check --controller external``) begins afresh at the
  end-of-run marker: it forgets the run's demands and samples (the next run's stamps start at
  0 again), drops the demands the player sent ahead of the end (stamped after the marker,
  arriving after it), and starts a new voltage writer, whose transient-local history would
  otherwise answer the next run's samples with this run's voltages.
* In lockstep the plant waits for the answer to each sample before it steps, and the demand
  player publishes ahead of the plant on the control-rate grid: a sample is answered with the
  newest demand stamped at or before it, once a demand stamped at or after it has arrived
  (then the answer is the same on every run).

The law is a PD on the motor angle around the angle a demand needs, with the holding voltage,
both for the nominal actuator at its design pad friction (0.35): the user's own knowledge of
their actuator, written in as constants.

    python tests/external_controller.py --ros-args -r __node:=my_controller
"""

from __future__ import annotations

import bisect
import sys

import rclpy
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

#: Motor angle per newton of clamp force at the design pad friction, rad/N.
RAD_PER_N = 0.0021600581584826023
#: Holding voltage per radian at the design pad friction, V/rad.
HOLD_V_PER_RAD = 0.006334393090685754
KP_V_PER_RAD = 3.0
KD_V_S_PER_RAD = 0.015
U_MAX_V = 12.0

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                 reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)


def voltage(theta_rad: float, omega_rad_s: float, demand_N: float) -> float:
    """The law: the motor voltage for an encoder sample and the demand in force."""
    theta_d = RAD_PER_N * demand_N
    u = HOLD_V_PER_RAD * theta_d + KP_V_PER_RAD * (theta_d - theta_rad) \
        - KD_V_S_PER_RAD * omega_rad_s
    return min(max(u, -U_MAX_V), U_MAX_V)


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class ExternalController(Node):
    def __init__(self) -> None:
        super().__init__('my_controller')
        self.lockstep = bool(self.declare_parameter('lockstep', True).value)
        self.demands: list[tuple[int, float]] = []      # (stamp ns, N), in stamp order
        self.pending: list[JointState] = []
        self.answered = 0
        self.ended_ns: int | None = None                # the last run's end, until the next
        self.pub = self.create_publisher(Vector3Stamped, 'ewb/motor_voltage', QOS)
        self.create_subscription(JointState, 'ewb/encoder', self.on_encoder, QOS)
        self.create_subscription(WrenchStamped, 'ewb/clamp_force_demand', self.on_demand, QOS)

    def on_demand(self, msg: WrenchStamped) -> None:
        entry = (stamp_ns(msg.header.stamp), msg.wrench.force.z)
        if self.ended_ns is not None:
            if entry[0] > self.ended_ns:
                return                                   # the ended run's lookahead
            self.ended_ns = None
        i = bisect.bisect_left(self.demands, entry)
        if i == len(self.demands) or self.demands[i][0] != entry[0]:
            self.demands.insert(i, entry)
        self.answer_ready()

    def on_encoder(self, msg: JointState) -> None:
        if not msg.position:                             # the end of the run
            self.ended_ns = stamp_ns(msg.header.stamp)
            self.demands.clear()
            self.pending.clear()
            self.destroy_publisher(self.pub)
            self.pub = self.create_publisher(Vector3Stamped, 'ewb/motor_voltage', QOS)
        elif msg.velocity:
            self.pending.append(msg)
            self.answer_ready()

    def answer_ready(self) -> None:
        while self.pending:
            sample = self.pending[0]
            t = stamp_ns(sample.header.stamp)
            if self.lockstep and not (self.demands and self.demands[-1][0] >= t):
                return                                   # its demand is still on its way
            i = bisect.bisect_right(self.demands, (t, float('inf')))
            demand = self.demands[i - 1][1] if i else 0.0
            out = Vector3Stamped()
            out.header.stamp = sample.header.stamp
            out.header.frame_id = self.get_fully_qualified_name()
            out.vector.x = voltage(sample.position[0], sample.velocity[0], demand)
            self.pub.publish(out)
            self.answered += 1
            self.pending.pop(0)


def main() -> None:
    rclpy.init(args=sys.argv)
    node = ExternalController()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.get_logger().info(f'answered {node.answered} samples')
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
