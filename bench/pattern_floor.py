"""The lockstep's message pattern without its work (a bench helper): what the
middleware alone costs per period when a period carries what the nodes' period carries.

Roles, one process each (``python pattern_floor.py ROLE SECONDS [RATE_HZ [CORNERS]]``; CORNERS
a comma-separated list of namespaces, one per plant/controller/player process, all of them
for the sink, as ``ewb-bringup --corners`` runs them):

plant
    publishes the encoder sample and then its three ground-truth samples (the plant node's
    clamp_force, pad_mu, plant_motor), and every 5th period its simulated time (the plant
    node's clock, every 5 ms); waits for the command that answers the sample, repeats;
    prints the periods per second. With RATE_HZ it paces the samples on the wall clock (as
    the realtime plant) and prints the encoder -> command round trips (p50, p99, max).
controller
    answers every encoder sample with the command, then publishes its two estimates (as the
    controller node does: the command first).
player
    publishes five demands per clock sample (the demand player's share: it follows the
    clock; with four corners here each player its own corner's clock, where the nodes have a
    clock authority in between).
sink
    takes everything on every topic and drops it, batched as the recorder takes
    (``take_batch_s``): a recorder without its bag.

Every topic with the nodes' QoS (reliable, transient local, 5000 deep; paced, as in realtime,
200 deep), serialized messages of the nodes' sizes, the suite's take loop, no law, no model, no
bag. The bench compares the lockstep's simulated s per wall s with this floor, and the realtime
round trip with the paced floor's: the remaining gap is the nodes' own Python.
"""

from __future__ import annotations

import json
import os
import sys
import time

from ewb_msgs_py import cdr, interface as ifc

PLANT_EXTRAS = ('clamp_force', 'pad_mu', 'plant_motor')
CONTROLLER_EXTRAS = ('pad_mu_hat', 'clamp_force_hat')
TOPICS = ('encoder', 'command', 'demand', 'clock', *PLANT_EXTRAS, *CONTROLLER_EXTRAS)
#: Periods per clock sample (the plant node's clock_period_s at 1 kHz).
CLOCK_EVERY = 5


def main() -> None:
    role, seconds = sys.argv[1], float(sys.argv[2])
    rate_hz = float(sys.argv[3]) if len(sys.argv) > 3 else 0.0
    corners = (sys.argv[4] if len(sys.argv) > 4 else '').split(',')
    from ewb_runtime.middleware import choose_middleware
    choose_middleware()
    import rclpy
    from ewb_runtime.take_loop import TakeLoop
    rclpy.init()
    corner_name = f'_{corners[0]}' if corners[0] and role != 'sink' else ''
    node = rclpy.create_node(f'pattern_floor_{role}{corner_name}')
    q = ifc.control_qos(lockstep=not rate_hz)      # paced: the realtime nodes' history
    loop = TakeLoop(node)
    vec = cdr.Vector3Writer('/floor')

    def name(topic: str, corner: str = corners[0]) -> str:
        return f'floor/{corner}/{topic}' if corner else f'floor/{topic}'

    def pub(topic: str, kind: object = ifc.Vector3Stamped) -> object:
        return node.create_publisher(kind, name(topic), q)

    if rate_hz:
        # Paced: the priorities ewb-bringup gives in realtime (the loops 50 with idle CPUs kept
        # polling, the player 45, the recorder 40).
        from ewb_runtime.realtime import hold_cpu_latency, quiet_gc, request_realtime_priority
        request_realtime_priority(node.get_logger(), {'sink': 40, 'player': 45}.get(role, 50))
        if role in ('plant', 'controller'):
            hold_cpu_latency(node.get_logger(), 0)
        quiet_gc()
    end = time.monotonic() + seconds + 20.0
    if role == 'sink':
        from ewb_recorder.recorder_node import CLOCK_QOS, TAKE_BATCH_S
        for corner in corners:
            for topic in TOPICS:
                kind = {'encoder': ifc.JointState, 'clock': ifc.Clock}.get(topic,
                                                                          ifc.Vector3Stamped)
                loop.subscribe(kind, name(topic, corner),
                               CLOCK_QOS if topic == 'clock' else q, lambda d, i: None)
        while time.monotonic() < end:
            if loop.spin_once(0.1):
                time.sleep(TAKE_BATCH_S)
    elif role == 'controller':
        cmd = pub('command')
        extras = [pub(t) for t in CONTROLLER_EXTRAS]

        def answer(data: bytes, info: object) -> None:
            t, _, _, pos, _ = cdr.decode_encoder(data)
            cmd.publish(vec(t, pos[0]))
            for p in extras:
                p.publish(vec(t, 1.0, 2.0, 3.0))
        loop.subscribe(ifc.JointState, name('encoder'), q, answer)
        while time.monotonic() < end:
            loop.spin_once(0.1)
    elif role == 'player':
        demand = pub('demand')

        def play(data: bytes, info: object) -> None:
            t = cdr.decode_clock(data)
            for k in range(CLOCK_EVERY):
                demand.publish(vec(t + k * 1_000_000, 1.0, 2.0, 3.0))
        loop.subscribe(ifc.Clock, name('clock'), ifc.CLOCK_QOS, play)
        while time.monotonic() < end:
            loop.spin_once(0.1)
    else:
        enc = pub('encoder', ifc.JointState)
        extras = [pub(t) for t in PLANT_EXTRAS]
        clock = node.create_publisher(ifc.Clock, name('clock'), ifc.CLOCK_PUBLISH_QOS)
        encode = cdr.EncoderWriter('/floor')
        answered = [-1]
        sub = loop.subscribe(ifc.Vector3Stamped, name('command'), q,
                             lambda d, i: answered.__setitem__(0, cdr.decode_vector3(d)[0]))
        # Every role's reader matched (the sink's too), as the launcher's start gate waits.
        while (enc.get_subscription_count() < 2 or clock.get_subscription_count() < 2
               or sub.get_publisher_count() < 1):
            time.sleep(0.05)
        time.sleep(1.0)
        k, t_end = 0, time.monotonic() + seconds
        t0 = time.monotonic()
        rtt = []
        while time.monotonic() < t_end:
            t_ns = k * 1_000_000
            if rate_hz:
                time.sleep(max(0.0, t0 + k / rate_hz - time.monotonic()))
            enc.publish(encode(t_ns, 1.0, 2.0))
            sent = time.monotonic()           # as the plant node measures it
            for p in extras:
                p.publish(vec(t_ns, 1.0, 2.0, 3.0))
            if k % CLOCK_EVERY == 0:
                clock.publish(cdr.encode_clock(t_ns))
            while answered[0] != t_ns:
                loop.spin_once(1.0)
            rtt.append(time.monotonic() - sent)
            k += 1
        rtt.sort()
        late = sum(1 for r in rtt if rate_hz and r > 1.0 / rate_hz)
        print(json.dumps({'periods': k, 'per_s': k / (time.monotonic() - t0),
                          'late_share': late / k,
                          'rtt_p50_us': 1e6 * rtt[k // 2], 'rtt_p99_us': 1e6 * rtt[int(0.99 * k)],
                          'rtt_max_us': 1e6 * rtt[-1]}), flush=True)
    os._exit(0)


if __name__ == '__main__':
    main()
