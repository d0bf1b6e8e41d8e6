"""The lockstep's message pattern without its work (a bench helper, issue 9): what the
middleware alone costs per period when a period carries what the nodes' period carries.

Roles, one process each (``python pattern_floor.py ROLE SECONDS``):

plant
    publishes the encoder sample and then its three ground-truth samples (the plant node's
    clamp_force, pad_mu, plant_motor), waits for the command that answers the sample, repeats;
    prints the periods per second.
controller
    answers every encoder sample with the command, then publishes its two estimates (as the
    controller node does: the command first).
player
    publishes one demand per encoder sample (the demand player's share).
sink
    takes everything on every topic and drops it (a recorder without its bag).

Every topic with the nodes' QoS (reliable, transient local, 5000 deep), serialized messages of
the nodes' sizes, the suite's take loop, no law, no model, no bag. The bench compares the
lockstep's simulated s per wall s with this floor: the remaining gap is the nodes' own Python.
"""

from __future__ import annotations

import json
import os
import sys
import time

from ewb_msgs_py import cdr, interface as ifc

PLANT_EXTRAS = ('clamp_force', 'pad_mu', 'plant_motor')
CONTROLLER_EXTRAS = ('pad_mu_hat', 'clamp_force_hat')
TOPICS = ('encoder', 'command', 'demand', *PLANT_EXTRAS, *CONTROLLER_EXTRAS)


def main() -> None:
    role, seconds = sys.argv[1], float(sys.argv[2])
    from ewb_runtime.middleware import choose_middleware
    choose_middleware()
    import rclpy
    from ewb_runtime.take_loop import TakeLoop
    rclpy.init()
    node = rclpy.create_node(f'pattern_floor_{role}')
    q = ifc.CONTROL_QOS
    loop = TakeLoop(node)
    vec = cdr.Vector3Writer('/floor')

    def pub(topic: str, kind: object = ifc.Vector3Stamped) -> object:
        return node.create_publisher(kind, f'floor/{topic}', q)

    end = time.monotonic() + seconds + 20.0
    if role == 'sink':
        for topic in TOPICS:
            kind = ifc.JointState if topic == 'encoder' else ifc.Vector3Stamped
            loop.subscribe(kind, f'floor/{topic}', q, lambda d, i: None)
        while time.monotonic() < end:
            loop.spin_once(0.1)
    elif role in ('controller', 'player'):
        if role == 'controller':
            cmd = pub('command')
            extras = [pub(t) for t in CONTROLLER_EXTRAS]
        else:
            cmd, extras = pub('demand'), []

        def answer(data: bytes, info: object) -> None:
            t, _, _, pos, _ = cdr.decode_encoder(data)
            cmd.publish(vec(t, pos[0]))
            for p in extras:
                p.publish(vec(t, 1.0, 2.0, 3.0))
        loop.subscribe(ifc.JointState, 'floor/encoder', q, answer)
        while time.monotonic() < end:
            loop.spin_once(0.1)
    else:
        enc = pub('encoder', ifc.JointState)
        extras = [pub(t) for t in PLANT_EXTRAS]
        encode = cdr.EncoderWriter('/floor')
        answered = [-1]
        sub = loop.subscribe(ifc.Vector3Stamped, 'floor/command', q,
                             lambda d, i: answered.__setitem__(0, cdr.decode_vector3(d)[0]))
        # Every role's reader matched (the sink's too), as the launcher's start gate waits.
        want = {'controller': 1, 'player': 1, 'sink': 1}
        while enc.get_subscription_count() < sum(want.values()) or sub.get_publisher_count() < 1:
            time.sleep(0.05)
        time.sleep(1.0)
        k, t_end = 0, time.monotonic() + seconds
        t0 = time.monotonic()
        while time.monotonic() < t_end:
            t_ns = k * 1_000_000
            enc.publish(encode(t_ns, 1.0, 2.0))
            for p in extras:
                p.publish(vec(t_ns, 1.0, 2.0, 3.0))
            while answered[0] != t_ns:
                loop.spin_once(1.0)
            k += 1
        print(json.dumps({'periods': k, 'per_s': k / (time.monotonic() - t0)}), flush=True)
    os._exit(0)


if __name__ == '__main__':
    main()
