"""Benchmark (not a test): the ROS loop against the middleware's own limits, same run, same
machine. Every row is reported next to its baseline and written to
``out/bench/ros.json``.

Rows
----
machine (baseline)
    ``hiccup.py``: a single-threaded SCHED_FIFO process above every node's priority sleeps to
    each 1 ms deadline and records how late it wakes, one pinned to each CPU (a sleeper sees
    only its own CPU's stalls), with each CPU's steal time - alone (``machine_idle``, 60 s),
    alone with idle CPUs kept polling (``machine_idle_polling``, 30 s, this process holding
    the 0 us CPU latency request the loops hold in realtime) and beside the realtime row
    (``machine_during_realtime``). Its stalls are the kernel's or the hypervisor's; the
    realtime row counts how many of its ERROR onsets came within 0.3 s after one on either
    CPU.
echo (baseline)
    Two processes ping-pong a serialized JointState (the encoder) and answer with a
    Vector3Stamped (the command) through the suite's take loop: the fastest a round trip
    through DDS goes here, as the nodes run (``choose_middleware``: shared memory on one host;
    idle CPUs kept polling, the CPU latency request ewb-bringup's realtime loops hold, this
    process holding it meanwhile; ``cpu_latency_granted`` says whether it was granted). Also
    with idle CPUs halting (``echo_take_loop_halting``: the default lockstep's baseline, and
    the echo as it was first measured).
    Also through rclpy's default executor, and over UDPv4 on loopback only
    (``fastdds_udpv4_loopback.xml``), for the cost of that choice.
pattern floor (baseline)
    ``pattern_floor.py``: the lockstep's messages per period (the plant's four samples, the
    controller's command and two estimates, a demand; a sink that takes them all, as the
    recorder) between processes that do nothing else - what the middleware alone allows with
    this message pattern; also with idle CPUs polling (``pattern_floor_polling``); paced at 1
    kHz with the nodes' priorities and CPU latency request (the realtime round trip's
    baseline), and for four corners (a plant, controller and player per corner, one sink).
lockstep
    Simulated seconds per wall second of ``ewb-bringup`` (recorder on: it is the collector),
    as it runs by default (idle CPUs halting); goal >= 0.8 of the halting echo's round trips
    per second (the echo is 1000 round trips per simulated second at 1 kHz); also as a share
    of the pattern floor. Then with ``--cpu-latency-us 0`` (``lockstep_cpus_polling``)
    against the polling echo and floor.
realtime
    ``ewb-bringup --mode realtime`` for ``--realtime-s`` (120 s by default) with the recorder:
    share of late periods, the encoder -> command round trip measured by the plant (p50/p99/
    max) against the echo's, and the number of ERRORs on /diagnostics (none is expected),
    with the onsets that followed a machine stall, and the stalls of its own the plant left out
    of its command timeout (``own_stalls``, ewb_runtime.run_clock). From the run's bag, each
    late period is found by the voltage the plant applied after it (``late_periods``; the
    plant's own count beside it) and set beside the probes' wake-ups 0.2 ms late or more
    (``near_stalls``): the late share without a stall of either CPU while the answer was due,
    for stalls of 0.2 / 0.5 / 1 / 5 ms, next to the share of all periods that had one
    (``late_near_stalls``); and the round trip as the recorder received the command, over
    every period and over those without such a stall (``round_trips_apart``). Then half as
    long with ``--cpu-latency-us -1`` (``realtime_idle_cpus_halting``): the loops' latency
    request's baseline.
four corners
    Lockstep with ``--corners fl,fr,rl,rr``: simulated seconds per wall second, also as a share
    of the four-corner pattern floor.
overhead
    ``ewb-bringup`` wall time minus the run itself, for 0.2, 1 and 3 s scenarios, with the
    phases from its ``overhead.json``.

Where the time goes (py-spy, the phase timestamps and the two baselines built for it; the
README's performance section has the measured table): the lockstep period is two DDS hops in
series (plant -> controller -> plant), each a publish, a wake-up of the reader's wait set and a
take, plus the law and the exact plant step in Python; the rest of a period's samples (ground
truth, estimates, /clock, the demand) are published beside that path, and every sample also
goes to the recorder.

Lockstep is CPU-bound (the machine ~97 % busy in a four-corner run, 146 k context switches
per second: ~66 per corner and period), and most of the CPU is the middleware's per message:
the pattern floor - the same eight samples per period, the plant's clock every 5 ms, the
player's five demands per clock, a sink batched as the recorder - between processes that do
nothing else reached 0.63-0.70 of the one-message echo (2026-12-14, after the latest
changes; 0.45-0.63 before, with an unbatched sink and a player per period), so 0.8 of the
echo is out of reach with this message pattern. The nodes reach 0.51-0.61 of that floor, four
corners 0.60-0.61 of theirs. py-spy (200 Hz, main threads, shared memory): the plant spends
50 % of its wall time in its publishes, 36 % waiting for and taking the command, 7 % in the
exact plant step; the controller 39 % in its publishes (29 % the command alone), 49 %
waiting/taking, 2 % in the law.

What is left between the nodes and the floor is their Python per period, run cold: the plant's
main thread, instrumented by hand (thread CPU, four corners): 66 us waiting, taking and
checking the command, 47 us in the driver and exact model step, 42 us publishing the encoder
sample, 50 us the other three - 205 us, against the floor plant's ~196 us for everything.
The step alone costs 9-11 us back to back, 18-36 us after a 0.3 ms sleep and 37-45 us after 8 MB
of other memory were touched (``plant_step_cpu``): in a run every period starts after the
other processes have had the core. Taking the recorder's messages in 2 ms batches
(``take_batch_s``) halved its main thread's CPU (205 against 415 us per period, four corners)
and ran lockstep 8-12 % faster for one corner, 5-6 % for four; the players' lookahead of 0.1 s
with several corners another 4-12 %. Tried and left: the corners pinned two per core (0.44-0.47x
against 0.52-0.54x unpinned), heartbeats every 0.5 s instead of 0.1 s (no change: the event
threads' CPU, ~30 us per period in each loop process, is not the heartbeats), the corner clock
every 20 ms instead of 5 ms (within the noise).

Later the same day the suite built rmw's LOCALHOST transport pair itself with a shared-memory
port of 8192 samples instead of 512 (``ewb_runtime/fastdds_localhost_profile.xml``; found
through the recorder's bench, where the overflowing port and its repairs were the whole loss).
Three runs after it: lockstep 2.05-2.31x (0.57-0.65 of the floor, which itself rose to
3511-3622 periods/s), four corners 0.61-0.68x, realtime late periods 0.35-0.37 % (0.50-0.70 %
before); the p99 round trip and the ERROR onsets about as before.

The realtime misses (late periods, the round trip's max, the fail-safe releases) come with
stalls of the machine itself: the FIFO sleeper beside the run is woken up to 105 ms late (on
the idle VM up to 8-10 ms in two runs, 121-138 ms in two others), and every release matched so
far (8 of 8, and 5 of 6 ERROR onsets in the last three bench runs) followed one of its
stalls. Paced at 1 kHz, the pattern floor's round trip is the nodes' within 12-29 % at p99, and
the floor's own p99 is 1.2-1.3x the echo's: the p99 goal is the message pattern's too.

Start-up is one Python process per node (imports ~0.15 s each, a DDS participant) - five on two
cores, both CPUs busy until the last node exists (sampled from /proc/stat every 50 ms) - then
discovery; stop is each node's flush of its reliable writers (one heartbeat period) and exit
(``os._exit`` after rclpy's shutdown), the recorder last. The /proc/stat samples showed both
CPUs idle for 0.25-0.3 s before the graph was complete: the first participants' five initial
announcements were over before the last ones existed, and the run waited for a periodic
announcement; twenty every 50 ms (the suite's profiles) took the connect phase from 0.96-0.98
s to 0.66-0.86 s. The stop waits one whole heartbeat period twice (the nodes', then the
recorder's): 0.05 s heartbeats took it from 0.28-0.33 s to 0.15-0.23 s, but made the realtime
loop later (0.40-0.68 % against 0.27-0.37 % late periods, 4 of 4 alternated 30 s pairs), so
the period stays 0.1 s. And OpenBLAS's thread
pool, which numpy starts on import, spun 0.43-0.57 CPU-s of a one-corner start; no EWB process
starts one now (``ewb_runtime.entry.single_threaded_blas``).

The ERROR onsets of the realtime runs: each followed a machine stall. The loops' timeouts now
leave out a stall that lands in a loop's wait (``ewb_runtime.run_clock``); what remains (four
evening runs, 2026-12-14): a stall of one CPU alone (99.5 ms: the threads on it did not run,
and the plant and the controller each found the other silent), a stall of both CPUs that the
plant's loop met in its work between
two waits (a command 85.5 ms old after 20 and 68 ms stalls; the work is never left out, since a
peer can hold a publish back there), a stall of one process' CPU alone longer than its peer's
timeout (the controller's CPU stalled 9.6 ms: a correct release), and a silence longer than a
peer's timeout after long stalls of both CPUs (the encoder silent 101.6 ms of the controller's
own running time after 96 and 70 ms stalls).

A reader that joins a realtime run is replayed each writer's history, and a stalled reader
that resumes is repaired from it, by the writers' own processes - the loops'. With 5000 kept, a
recorder joining a realtime ewb-bringup cost 4-11 fail-safe releases (3 runs); realtime keeps
200 now (``ifc.REALTIME_CONTROL_QOS``): 0-1. What is left of them comes with the kernel's RT
throttling (FIFO processes over 95 % of a CPU in a second are stalled, the loops with them): in
the fault campaign's loop 0 releases in 6 joins with throttling off, against releases in 5 of
17 joins of a normal-priority recorder and 4 of 4 of a FIFO 40 one with it on. The two
bench runs after that change (2026-12-14 night, a slower machine): realtime late periods 0.61
and 0.68 %, p99 round trip 668 and 708 us, ERROR onsets 0 and 2 (one of them with no machine
stall of 5 ms or more beside it) - the steady run not distinguishable from before in two runs.

The final code's three runs (2026-12-15, runs 7-9, on a host that slowed through the hour:
the halting echo 5706, 3876, 2955 round trips/s): late periods 0.46, 0.74 and 2.08 %, of which
0.21, 0.32 and 1.52 % of all periods had no CPU stall of 0.2 ms or more while their answer was
due (an estimate: a probe sees a stall under 1 ms only when one of its deadlines falls in it).
Such stalls came in 0.49-1.16 % of all periods but in 24-54 % of the late ones. The paced
floor stayed at 0.11-0.12 % late throughout, so on the slow host it is the nodes' work per
period that misses the deadline. The probes' stalls are mostly periodic: 77 of the 88 stalls
of 5 ms or more beside run 8's realtime run (81 of 89 in run 9), and 17 of 18 on the idle
machine with CPUs polling, began within one 10 ms window of the wall clock's 0.1 s, 5-10 ms
long, mostly one CPU at a time (``stall_phase``); with CPUs halting they are spread wider.
Every release followed one, about 10 ms after it began. The round trip at the recorder (its
receive time, not the plant's) has a p99 of 720, 1133 and 1941 us over every period and 693,
961 and 1818 us without those stalls: the stalls make a small part of it.

Usage: python bench/bench_ros.py [--realtime-s S] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Callable

from ewb_msgs_py import names as ifc_names

BIN = Path(sys.executable).parent
OUT = Path(__file__).resolve().parents[1] / 'out' / 'bench'

ECHO = textwrap.dedent("""
    import sys, time, json, threading, rclpy
    from rclpy.executors import SingleThreadedExecutor
    from ewb_msgs_py import cdr, interface as ifc
    from ewb_runtime.take_loop import TakeLoop
    role, kind, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    rclpy.init()
    node = rclpy.create_node('bench_echo_' + role)
    q = ifc.CONTROL_QOS
    encode_cmd, encode_enc = cdr.Vector3Writer('/bench'), cdr.EncoderWriter('/bench')
    if role == 'server':
        pub = node.create_publisher(ifc.Vector3Stamped, 'bench/pong', q)
        if kind == 'executor':
            node.create_subscription(ifc.JointState, 'bench/ping',
                                     lambda m: pub.publish(ifc.scalar_msg(0, m.position[0])), q)
            ex = SingleThreadedExecutor(); ex.add_node(node)
            end = time.monotonic() + seconds + 15
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.1)
        else:
            loop = TakeLoop(node)
            def answer(data, info):
                t, _, _, pos, _ = cdr.decode_encoder(data)
                pub.publish(encode_cmd(t, pos[0]))
            loop.subscribe(ifc.JointState, 'bench/ping', q, answer)
            end = time.monotonic() + seconds + 15
            while time.monotonic() < end:
                loop.spin_once(0.1)
    else:
        pub = node.create_publisher(ifc.JointState, 'bench/ping', q)
        got = threading.Event()
        if kind == 'executor':
            sub = node.create_subscription(ifc.Vector3Stamped, 'bench/pong',
                                           lambda m: got.set(), q)
            ex = SingleThreadedExecutor(); ex.add_node(node)
            threading.Thread(target=ex.spin, daemon=True).start()
            def ping():
                pub.publish(ifc.encoder_msg(0, 1.0, 2.0))
                got.wait(1.0); got.clear()
        else:
            loop = TakeLoop(node)
            n = [0]
            sub = loop.subscribe(ifc.Vector3Stamped, 'bench/pong', q,
                                 lambda d, i: n.__setitem__(0, n[0] + 1))
            def ping():
                before = n[0]
                pub.publish(encode_enc(0, 1.0, 2.0))
                while n[0] == before:
                    loop.spin_once(1.0)
        while pub.get_subscription_count() == 0 or sub.get_publisher_count() == 0:
            time.sleep(0.05)
        time.sleep(1.0)
        rtt = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            t0 = time.monotonic()
            ping()
            rtt.append(time.monotonic() - t0)
        rtt.sort()
        n = len(rtt)
        import os
        print(json.dumps({'round_trips': n, 'per_s': n / seconds,
                          'p50_us': 1e6 * rtt[n // 2], 'p99_us': 1e6 * rtt[int(0.99 * n)],
                          'max_us': 1e6 * rtt[-1],
                          'shared_memory': '/dev/shm/fastrtps' in open('/proc/self/maps').read()}),
              flush=True)
        os._exit(0)
""")


def echo(kind: str, seconds: float = 5.0, transports: str = 'as the nodes') -> dict:
    """Round trips between two bare processes; ``transports`` as the nodes run (the suite's
    profile, Fast DDS' and rmw's transports: shared memory on one host) or ``UDPv4`` (UDPv4 on
    loopback only, ``fastdds_udpv4_loopback.xml``, for the cost of that choice). The result
    says whether shared memory was mapped."""
    from ewb_runtime.middleware import PROFILE_ENVS
    with tempfile.NamedTemporaryFile('w', suffix='.py', delete=False) as fh:
        fh.write(ECHO)
    env = dict(os.environ)
    if transports == 'UDPv4':
        xml = Path(__file__).with_name('fastdds_udpv4_loopback.xml')
        env.update({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                    **{e: str(xml) for e in PROFILE_ENVS}})
    server = subprocess.Popen([sys.executable, fh.name, 'server', kind, str(seconds)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        out = subprocess.run([sys.executable, fh.name, 'client', kind, str(seconds)],
                             capture_output=True, text=True, timeout=seconds + 60, env=env)
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        server.kill()
        server.wait()
        os.unlink(fh.name)


def pattern_floor(seconds: float = 5.0, rate_hz: float = 0.0, corners: str = '') -> dict:
    """The lockstep's message pattern without the nodes' work (``pattern_floor.py``): periods
    per second of a plant, controller, player and sink that only publish and take; with
    ``rate_hz`` paced as the realtime plant, for its round trips; with ``corners`` (a comma
    list) a plant, controller and player per corner and one sink, and the slowest corner's
    figures."""
    script = str(Path(__file__).with_name('pattern_floor.py'))
    names = corners.split(',')

    def start(role: str, corner: str, out: int | None = subprocess.DEVNULL) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, script, role, str(seconds), str(rate_hz), corner],
                                stdout=out, stderr=subprocess.DEVNULL, text=True)
    others = [start('sink', corners)] + [start(role, c) for c in names
                                         for role in ('controller', 'player')]
    plants = [start('plant', c, subprocess.PIPE) for c in names]
    try:
        results = [json.loads(p.communicate(timeout=seconds + 90)[0].strip().splitlines()[-1])
                   for p in plants]
        return min(results, key=lambda r: r['per_s'])
    finally:
        for p in others + plants:
            p.kill()
            p.wait()


def plant_step_cold(n: int = 3000) -> dict:
    """The plant node's per-period Python (driver step, exact model step) in this process,
    CPU per period: back to back (hot caches), after a 0.3 ms sleep (the core idles, as between
    two lockstep periods), and after 8 MB of other memory were touched (what the other
    processes of a run leave in the caches)."""
    import numpy as np
    from ewb_plant.driver import MotorDriver
    from ewb_plant.params import nominal_params
    from ewb_plant.simulator import EWBSimulator
    p = nominal_params()
    sim, drv = EWBSimulator(p, 0.35), MotorDriver(p)
    drv.command(1.0, 0.0)
    sim.step(0.0, 0.001)                      # the discretization, once
    other = np.ones(8 << 20, dtype=np.uint8)
    out = {}
    for mode in ('hot', 'after_sleep', 'after_eviction'):
        total, t = 0.0, 0.0
        for _ in range(n):
            if mode == 'after_sleep':
                time.sleep(0.0003)
            elif mode == 'after_eviction':
                other[::64] += 1
            c0 = time.thread_time()
            theta, omega = sim.measurement()
            d = drv.step(t, theta, omega)
            drv.command(1.0, t)
            sim.step(d.voltage_V, 0.001)
            total += time.thread_time() - c0
            t += 0.001
        out[f'{mode}_us'] = 1e6 * total / n
    return out


def hiccup_probe(seconds: float) -> list[subprocess.Popen]:
    """The machine's scheduling stalls (``hiccup.py``), measured beside a run: one probe
    pinned to each CPU this process may use (a probe sees only its own CPU's stalls)."""
    return [subprocess.Popen([sys.executable, str(Path(__file__).with_name('hiccup.py')),
                              str(seconds), '90', str(cpu)], stdout=subprocess.PIPE, text=True)
            for cpu in sorted(os.sched_getaffinity(0))]


def probe_result(probes: list[subprocess.Popen], stop: bool = False,
                 keep_wakes: bool = False) -> dict:
    """The probes' reports merged (``stop``: end them first): the worst CPU's figures, every
    CPU's stalls in time order (each with its CPU), each CPU's own report, and how many
    wake-ups were 0.2 ms late or more (``keep_wakes``: also the list of them, each with its
    CPU, in time order)."""
    per_cpu = []
    for p in probes:
        if stop:
            p.terminate()
        out = p.communicate()[0]
        if out.strip():
            per_cpu.append(json.loads(out))
    if not per_cpu:
        return {}
    events = sorted(({**e, 'cpu': m['cpu']} for m in per_cpu for e in m['events']),
                    key=lambda e: e['wall_s'])
    wakes = sorted([*w, m['cpu']] for m in per_cpu for w in m.get('wakes', []))
    return {'fifo': all(m['fifo'] for m in per_cpu),
            'seconds': min(m['seconds'] for m in per_cpu),
            'p99_us': max(m['p99_us'] for m in per_cpu),
            'max_ms': max(m['max_ms'] for m in per_cpu),
            'steal_ms': sum(m['steal_ms'] for m in per_cpu),
            'stalls_over_5ms': len(events),
            'stalls_over_20ms': sum(1 for e in events if e['late_ms'] >= 20.0),
            'events': events, 'wakes_over_200us': len(wakes),
            'stall_phase': stall_phase([e['wall_s'] for e in events]),
            **({'wakes': wakes} if keep_wakes else {}),
            'per_cpu': [{k: v for k, v in m.items() if k not in ('events', 'wakes')}
                        for m in per_cpu]}


def stall_phase(starts_s: list[float], period_s: float = 0.1, window_s: float = 0.01) -> dict:
    """Where in a wall-clock period the stalls begin: the ``window_s`` (from ``phase_ms`` into
    each ``period_s`` of the wall clock, circular) holding the most stall starts, and their
    share. Starts spread evenly give about window / period (0.1); a host that stops its
    vCPUs on its own schedule (CPU time accounted per period) puts most of them in one."""
    if not starts_s:
        return {'phase_ms': None, 'share': 0.0, 'stalls': 0}
    ms = [int((t % period_s) * 1e3) for t in starts_s]
    n_bins, w = int(round(period_s * 1e3)), int(round(window_s * 1e3))
    count = [0] * n_bins
    for m in ms:
        count[m % n_bins] += 1
    best = max(range(n_bins), key=lambda i: sum(count[(i + j) % n_bins] for j in range(w)))
    inside = sum(count[(best + j) % n_bins] for j in range(w))
    return {'phase_ms': best, 'share': inside / len(ms), 'stalls': len(ms)}


def polling(measure: Callable[[], dict]) -> dict:
    """``measure()`` with idle CPUs kept polling: the 0 us CPU latency request ewb-bringup's
    loops hold while they run, held by this process meanwhile (the nodes' condition, for a
    baseline)."""
    from ewb_runtime.realtime import hold_cpu_latency, release_cpu_latency

    class _Log:
        def warn(self, msg: str) -> None:
            print(msg, file=sys.stderr)
    granted = hold_cpu_latency(_Log(), 0)
    try:
        return {**measure(), 'cpu_latency_granted': granted}
    finally:
        release_cpu_latency()


def stalls_at(errors_s: list[float], probe: dict, before_s: float = 0.3) -> int:
    """How many ERROR onsets came at most ``before_s`` after a machine stall began, on any CPU
    (a late command is judged 10 ms after it was due, the silence of the encoder after 50 ms)."""
    starts = [e['wall_s'] for e in probe.get('events', [])]
    return sum(1 for t in errors_s if any(0.0 <= t - s0 <= before_s for s0 in starts))


def late_periods(samples_ns: list[int], command_V: dict[int, float],
                 applied_V: dict[int, float], failsafe_ns: list[tuple[int, int]] = ()
                 ) -> tuple[list[int], int]:
    """The late periods of a realtime run as its bag shows them: the stamps of the samples
    (sorted, each once) whose command the plant did not apply in the step after them (the
    step's applied voltage, published with the next sample, is not that command, or no
    command answered the sample), and how many consecutive pairs could be judged (the next
    sample's motor topic recorded, the sample outside every ``failsafe_ns`` window).

    An estimate of the plant's own count, which the bench reports beside it: the plant
    counts a period late when the answer to its last sample has not arrived at the next
    deadline and steps with the command it has. A late period whose old command equals the
    new one (a saturated law) is missed; a period on time whose command the driver changed
    (clipping, the over-force guard, actuator effects - the bench runs have none - or a
    release, hence the windows) would be counted."""
    late, judged = [], 0
    for s0, s1 in zip(samples_ns, samples_ns[1:]):
        if s1 not in applied_V or any(a <= s0 <= b for a, b in failsafe_ns):
            continue
        judged += 1
        if command_V.get(s0) != applied_V[s1]:
            late.append(s0)
    return late, judged


def near_stalls(t_s: list[float], wakes: list[list[float]], stall_ms: float,
                before_s: float = 0.25e-3, after_s: float = 1.0e-3) -> list[bool]:
    """For each sample time: had a CPU of the machine stalled at least ``stall_ms`` while its
    answer was due? A probe wake-up (``hiccup.py``'s ``wakes``: deadline s, lateness us) that
    late whose stall - from its deadline to its wake-up - overlaps [t - ``before_s``,
    t + ``after_s``]."""
    import numpy as np
    t = np.asarray(t_s, dtype=float)
    w = sorted((a, a + 1e-6 * us) for a, us, *_ in wakes if us >= 1e3 * stall_ms)
    if not w or not len(t):
        return [False] * len(t)
    starts = np.array([a for a, _ in w])
    ends_max = np.maximum.accumulate(np.array([e for _, e in w]))
    i = np.searchsorted(starts, t + after_s, side='right')
    return [bool(b) for b in (i > 0) & (ends_max[np.maximum(i - 1, 0)] >= t - before_s)]


def late_near_stalls(late_s: list[float], periods_s: list[float], wakes: list[list[float]],
                     thresholds_ms: tuple[float, ...] = (0.2, 0.5, 1.0, 5.0)) -> list[dict]:
    """How many late periods had a CPU stalled while their answer was due (``near_stalls``),
    for each stall length; beside it the share of all periods with such a stall: a stall near
    a late period means something only where it is much rarer near the others."""
    out = []
    for thr in thresholds_ms:
        n_late = sum(near_stalls(late_s, wakes, thr))
        n_all = sum(near_stalls(periods_s, wakes, thr))
        out.append({'stall_ms': thr, 'late_periods': len(late_s), 'late_with_stall': int(n_late),
                    'late_share_without_stall': (len(late_s) - n_late) / max(1, len(periods_s)),
                    'share_of_all_periods_with_stall': n_all / max(1, len(periods_s))})
    return out


def round_trips_apart(samples_s: list[float], rtt_s: list[float], wakes: list[list[float]],
                      stall_ms: float = 0.2) -> dict:
    """The round trip's percentiles (us) over every answered period and over those with no
    CPU stalled ``stall_ms`` or more while the answer was due (``near_stalls``)."""
    import numpy as np
    r = np.asarray(rtt_s, dtype=float)
    calm = ~np.asarray(near_stalls(samples_s, wakes, stall_ms), dtype=bool)

    def q(x: np.ndarray) -> dict:
        if not len(x):
            return {'n': 0}
        return {'n': int(len(x)), 'p50_us': 1e6 * float(np.percentile(x, 50)),
                'p99_us': 1e6 * float(np.percentile(x, 99)), 'max_us': 1e6 * float(x.max())}
    return {'stall_ms': stall_ms, 'every_period': q(r), 'no_stall': q(r[calm])}


def bringup(*args: str, duration: float, keep: bool = True, periods: bool = False) -> dict:
    """An ``ewb-bringup`` run with its bag read (``keep``): ERROR statuses and onsets, and
    with ``periods`` the one corner's sample stamps, late periods and round trips under
    ``_periods`` (taken out by ``realtime_run``, not written to the report)."""
    with tempfile.TemporaryDirectory() as out:
        t0 = time.monotonic()
        r = subprocess.run([str(BIN / 'ewb-bringup'), *args, '--duration', str(duration),
                            '--out', f'{out}/run', '--record', f'{out}/bag'],
                           capture_output=True, text=True, timeout=1800)
        wall = time.monotonic() - t0
        res: dict = {'exit_code': r.returncode, 'total_wall_s': wall}
        run = Path(out) / 'run'
        for name in ('timing', 'metrics', 'overhead'):
            p = run / f'{name}.json'
            res[name] = json.loads(p.read_text()) if p.exists() else {}
        errors, onsets, last, messages = 0, [], -1.0, []
        samples: list[int] = []
        command_V: dict[int, float] = {}
        applied_V: dict[int, float] = {}
        command_log_ns: dict[int, int] = {}
        failsafe_ns: list[tuple[int, int]] = []
        releasing, entered = False, 0
        if keep and (Path(out) / 'bag' / 'metadata.yaml').exists():
            from ewb_msgs_py.interface import stamp_to_ns
            from ewb_recorder.bag import read_messages
            for topic, log_ns, _, arr in read_messages(Path(out) / 'bag'):
                # One corner's topics (no namespace): the late periods' moments.
                if periods and topic == f'/{ifc_names.ENCODER}':
                    samples.append(stamp_to_ns(arr.header.stamp))
                elif periods and topic == f'/{ifc_names.MOTOR_VOLTAGE}':
                    t_ns = stamp_to_ns(arr.header.stamp)
                    command_V[t_ns] = float(arr.vector.x)
                    # The recorder's receive time: not the plant's (the recorder's own
                    # scheduling is in it), the only per-period one a bag has.
                    command_log_ns[t_ns] = log_ns
                elif periods and topic == f'/{ifc_names.PLANT_MOTOR}':
                    applied_V[stamp_to_ns(arr.header.stamp)] = float(arr.vector.y)
                elif topic == '/diagnostics':
                    t_ns = stamp_to_ns(arr.header.stamp)
                    for st in arr.status:
                        if periods and st.name == '/ewb_plant':
                            # A release: its periods apply the driver's voltage, not the
                            # command. The ERROR is published from the loop right after the
                            # entry step (2 ms before it: the late periods that led to it
                            # stay judged); the window ends 20 ms after a status without it,
                            # stamped after the entry (not a summary taken before it).
                            now = st.level in (2, b'\x02') and 'no valid command' in st.message
                            if now and not releasing:
                                entered = t_ns
                                failsafe_ns.append((entered - 2_000_000, 2**62))
                                releasing = True
                            elif releasing and not now and t_ns > entered:
                                failsafe_ns[-1] = (failsafe_ns[-1][0], t_ns + 20_000_000)
                                releasing = False
                    # (the bag reader gives the level as an int, rclpy as one byte)
                    bad = [st for st in arr.status if st.level in (2, b'\x02')]
                    n = len(bad)
                    errors += n
                    if n and len(messages) < 20:
                        messages.append([log_ns * 1e-9, bad[0].name, bad[0].message[:160]])
                    # An onset: an ERROR with none in the second before it (a fault's
                    # ERRORs from several nodes are one onset).
                    if n and log_ns * 1e-9 - last > 1.0:
                        onsets.append(log_ns * 1e-9)
                    if n:
                        last = log_ns * 1e-9
        res['error_statuses'] = errors
        res['error_onsets_wall_s'] = onsets
        res['error_messages'] = messages
        if periods and samples:
            # The end-of-run marker repeats the last stamp; a sample lost on one topic only
            # is still a period (the pairs must be consecutive periods).
            samples = sorted(set(samples) | set(applied_V))
            late, res['late_judged_pairs'] = late_periods(samples, command_V, applied_V,
                                                          failsafe_ns)
            res['failsafe_windows_ns'] = failsafe_ns
            res['_periods'] = {'samples_ns': samples, 'late_ns': late,
                               'round_trips_ns': [(s, command_log_ns[s] - s) for s in samples
                                                  if s in command_log_ns]}
        if r.returncode != 0:
            res['stderr'] = r.stderr[-1500:]
    return res


def realtime_run(seconds: float, *args: str) -> dict:
    """A realtime ``ewb-bringup`` run with the probes beside it (``machine``) and the count
    of its ERROR onsets that followed a machine stall."""
    probe = hiccup_probe(seconds + 120.0)
    res = bringup('--mode', 'realtime', '--mu', '0.35', *args, duration=seconds, periods=True)
    res['machine'] = probe_result(probe, stop=True, keep_wakes=True)
    res['error_onsets_after_a_machine_stall'] = stalls_at(res['error_onsets_wall_s'],
                                                          res['machine'])
    wakes = res['machine'].pop('wakes', [])
    p = res.pop('_periods', None)
    if p:
        samples, late, trips = p['samples_ns'], p['late_ns'], p['round_trips_ns']
        res['late_in_bag'] = len(late)
        res['late_near_stalls'] = late_near_stalls([1e-9 * s for s in late],
                                                   [1e-9 * s for s in samples], wakes)
        res['round_trip_at_the_recorder'] = round_trips_apart(
            [1e-9 * s for s, _ in trips], [1e-9 * r for _, r in trips], wakes)
    return res


def _realtime(rt: dict, seconds: float) -> str:
    t = rt['timing']
    return (f'{seconds:g} s without the loops latency request: late '
            f'{100 * (t.get("late_share") or 0):.2f} %, rtt p99 {t.get("rtt_p99_us")} max '
            f'{t.get("rtt_max_us")} us, {len(rt["error_onsets_wall_s"])} ERROR onsets '
            f'({rt["error_onsets_after_a_machine_stall"]} after a machine stall), fail-safe '
            f'entries {t.get("failsafe_entries")}, the plant\'s own stalls {t.get("own_stalls")}')


def _late_apart(rt: dict) -> str:
    rows = rt.get('late_near_stalls')
    if not rows:
        return 'no bag'
    t = rt['timing']
    return (f'{rt["late_in_bag"]} late periods in the bag ({t.get("late")} by the plant, '
            f'{len(rt.get("failsafe_windows_ns", []))} release windows left out; clipped '
            f'{t.get("clipped_commands")}, guarded {t.get("guarded_periods")}); without a CPU '
            'stall while the answer was due: ' + ', '.join(
                f'{100 * r["late_share_without_stall"]:.2f} % (stalls >= {r["stall_ms"]:g} ms: '
                f'{r["late_with_stall"]} late periods, '
                f'{100 * r["share_of_all_periods_with_stall"]:.2f} % of all)' for r in rows))


def _rtt_apart(rt: dict) -> str:
    r = rt.get('round_trip_at_the_recorder')
    if not r or not r['every_period'].get('n'):
        return 'no bag'
    a, c = r['every_period'], r['no_stall']
    return (f'command at the recorder - sample stamp: p50 {a["p50_us"]:.0f} p99 {a["p99_us"]:.0f} '
            f'max {a["max_us"]:.0f} us; {c["n"]} of {a["n"]} periods with no stall >= '
            f'{r["stall_ms"]:g} ms: p99 {c["p99_us"]:.0f} max {c["max_us"]:.0f} us')


def _stalls(m: dict) -> str:
    if not m:
        return 'no probe result'
    ph = m['stall_phase']
    return (f'{m["seconds"]:.0f} s: max {m["max_ms"]:.1f} ms, {m["stalls_over_5ms"]} stalls '
            f'>= 5 ms, {m["stalls_over_20ms"]} >= 20 ms, on {len(m["per_cpu"])} CPUs; p99 '
            f'{m["p99_us"]:.0f} us; {m.get("wakes_over_200us", 0) / max(m["seconds"], 1e-9):.1f} '
            f'wake-ups >= 0.2 ms late per s; steal {m["steal_ms"]:.0f} ms (FIFO: {m["fifo"]}); '
            f'{100 * ph["share"]:.0f} % of the 5 ms stalls begin {ph["phase_ms"]}-'
            f'{((ph["phase_ms"] or 0) + 10) % 100} ms into a wall-clock 0.1 s')


def rt_throttling() -> dict:
    """The kernel's RT throttling: SCHED_FIFO threads together get at most runtime of each
    period on a CPU, then wait out the rest of it - the loops with them (README, real-time
    limits). A runtime of -1 is off."""
    out = {}
    for key in ('sched_rt_runtime_us', 'sched_rt_period_us'):
        try:
            out[key] = int(Path(f'/proc/sys/kernel/{key}').read_text())
        except (OSError, ValueError):
            out[key] = None
    return out


def _throttling(k: dict) -> str:
    runtime, period = k.get('sched_rt_runtime_us'), k.get('sched_rt_period_us')
    if runtime is None or not period:
        return 'not readable'
    if runtime < 0:
        return 'off (sched_rt_runtime_us -1)'
    return (f'on: FIFO threads get {100 * runtime / period:.0f} % of each CPU per '
            f'{period / 1e6:g} s, then are stalled')


def main() -> int:
    # The nodes' middleware settings, for this process's participants too.
    from ewb_runtime.middleware import choose_middleware
    choose_middleware()
    ap = argparse.ArgumentParser()
    ap.add_argument('--realtime-s', type=float, default=120.0)
    ap.add_argument('--quick', action='store_true', help='short runs (a smoke test)')
    args = ap.parse_args()
    os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    rt_s = 10.0 if args.quick else args.realtime_s
    idle_s = 10.0 if args.quick else 60.0
    report: dict = {'kernel_rt_throttling': rt_throttling(),
                    'machine_idle': probe_result(hiccup_probe(idle_s)),
                    'machine_idle_polling': polling(
                        lambda: probe_result(hiccup_probe(idle_s / 2))),
                    'echo_take_loop': polling(lambda: echo('take')),
                    'echo_take_loop_halting': echo('take'),
                    'echo_default_executor': polling(lambda: echo('executor')),
                    'echo_take_loop_udpv4': polling(lambda: echo('take', transports='UDPv4')),
                    'plant_step_cpu': plant_step_cold(),
                    'pattern_floor': pattern_floor(),
                    'pattern_floor_polling': polling(pattern_floor),
                    # (paced: its plant and controller hold the request themselves)
                    'pattern_floor_1khz': pattern_floor(10.0 if args.quick else 30.0, 1000.0)}
    e = report['echo_take_loop']
    # Lockstep as ewb-bringup runs it by default (no CPU latency request: idle CPUs halt),
    # against the baselines measured so; and with --cpu-latency-us 0 against the polling ones.
    eh = report['echo_take_loop_halting']
    for key, extra, echo_, floor in (
            ('lockstep', (), eh, report['pattern_floor']),
            ('lockstep_cpus_polling', ('--cpu-latency-us', '0'), e,
             report['pattern_floor_polling'])):
        lock = bringup('--mode', 'lockstep', '--mu', '0.6', *extra, duration=5.0)
        lock['sim_s_per_wall_s'] = 5.0 / lock['timing'].get('run_wall_s', float('inf'))
        lock['ratio_to_echo'] = lock['sim_s_per_wall_s'] * 1000.0 / echo_['per_s']
        lock['ratio_to_floor'] = lock['sim_s_per_wall_s'] * 1000.0 / floor['per_s']
        report[key] = lock
    lock, lockp = report['lockstep'], report['lockstep_cpus_polling']
    rt = realtime_run(rt_s)
    m_rt = rt.pop('machine')
    t = rt['timing']
    rt['late_share'] = t.get('late_share')
    rt['rtt_p99_to_echo_p99'] = t.get('rtt_p99_us', float('nan')) / e['p99_us']
    f1k = report['pattern_floor_1khz']
    rt['rtt_p99_to_floor_p99'] = t.get('rtt_p99_us', float('nan')) / f1k['rtt_p99_us']
    report['realtime'] = rt
    report['machine_during_realtime'] = m_rt
    # The same run with halting idle CPUs (the loops ask no latency), shorter: the baseline of
    # the loops' latency request.
    report['realtime_idle_cpus_halting'] = halt = realtime_run(rt_s / 2, '--cpu-latency-us', '-1')
    four = bringup('--mode', 'lockstep', '--corners', 'fl,fr,rl,rr',
                   '--mu', 'fl=0.6,fr=0.6,rl=0.3,rr=0.3', duration=2.0)
    walls = [c.get('run_wall_s', float('inf')) for c in four['timing'].values()] \
        if isinstance(four['timing'], dict) and four['timing'] else [float('inf')]
    four['sim_s_per_wall_s'] = 2.0 / max(walls)
    report['pattern_floor_four_corners'] = f4 = pattern_floor(corners='fl,fr,rl,rr')
    four['ratio_to_floor'] = four['sim_s_per_wall_s'] * 1000.0 / f4['per_s']
    report['four_corners_lockstep'] = four
    report['overhead'] = {}
    for d in (0.2, 1.0, 3.0):
        o = bringup('--mode', 'lockstep', '--mu', '0.6', duration=d, keep=False)
        report['overhead'][str(d)] = {'total_wall_s': o['total_wall_s'],
                                      'overhead_s': o['overhead'].get('overhead_s'),
                                      'phases': o['overhead']}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / 'ros.json').write_text(json.dumps(report, indent=2) + '\n')

    x = report['echo_default_executor']
    m = report['echo_take_loop_udpv4']
    late = 100 * (rt['late_share'] or 0)
    rtt = f'rtt p50 {t.get("rtt_p50_us")} p99 {t.get("rtt_p99_us")} max {t.get("rtt_max_us")} us'
    rows = [
        ('echo, take loop', f'{e["per_s"]:7.0f} round trips/s  p50 {e["p50_us"]:6.0f} us  '
                            f'p99 {e["p99_us"]:6.0f} us  max {e["max_us"]:7.0f} us'),
        ('echo, take loop, halting', f'{eh["per_s"]:7.0f} round trips/s  p50 '
                                     f'{eh["p50_us"]:6.0f} us  p99 {eh["p99_us"]:6.0f} us  max '
                                     f'{eh["max_us"]:7.0f} us'),
        ('echo, default executor', f'{x["per_s"]:7.0f} round trips/s  '
                                   f'p50 {x["p50_us"]:6.0f} us  p99 {x["p99_us"]:6.0f} us'),
        ('echo, take loop, UDPv4', f'{m["per_s"]:7.0f} round trips/s  p50 {m["p50_us"]:6.0f} us  '
                                 f'p99 {m["p99_us"]:6.0f} us  max {m["max_us"]:7.0f} us'),
        ('pattern floor', f'{report["pattern_floor"]["per_s"]:7.0f} periods/s (the lockstep\'s '
                          'messages, no work); CPUs polling '
                          f'{report["pattern_floor_polling"]["per_s"]:7.0f}/s'),
        ('plant step, CPU', 'hot {hot_us:.1f} us, after a sleep {after_sleep_us:.1f} us, after '
                            'an eviction {after_eviction_us:.1f} us per period'.format(
                                **report['plant_step_cpu'])),
        ('pattern floor, 1 kHz', f'rtt p50 {f1k["rtt_p50_us"]:6.0f} us  p99 '
                                 f'{f1k["rtt_p99_us"]:6.0f} us  max {f1k["rtt_max_us"]:7.0f} us  '
                                 f'late {100 * f1k.get("late_share", 0.0):.2f} %'),
        ('lockstep', f'{lock["sim_s_per_wall_s"]:.2f} x real time = '
                     f'{lock["ratio_to_echo"]:.2f} of the halting echo (goal >= 0.8), '
                     f'{lock["ratio_to_floor"]:.2f} of the pattern floor'),
        ('lockstep, CPUs polling', f'{lockp["sim_s_per_wall_s"]:.2f} x real time = '
                                   f'{lockp["ratio_to_echo"]:.2f} of the polling echo, '
                                   f'{lockp["ratio_to_floor"]:.2f} of the polling floor'),
        (f'realtime 1 kHz, {rt_s:g} s',
         f'late {late:.2f} % (goal <= 0.5 %), {rtt}; '
         f'p99 / echo p99 {rt["rtt_p99_to_echo_p99"]:.2f} (goal <= 1.2), / the 1 kHz floor\'s '
         f'{rt["rtt_p99_to_floor_p99"]:.2f}; '
         f'ERROR statuses {rt["error_statuses"]} ({len(rt["error_onsets_wall_s"])} onsets, '
         f'{rt["error_onsets_after_a_machine_stall"]} after a machine stall), '
         f'fail-safe entries {t.get("failsafe_entries")}, the plant\'s own stalls left out of '
         f'its timeout {t.get("own_stalls")}'),
        ('realtime: late, no stall', _late_apart(rt)),
        ('realtime: rtt, no stall', _rtt_apart(rt)),
        ('realtime, CPUs halting', _realtime(halt, rt_s / 2)),
        ('kernel RT throttling', _throttling(report['kernel_rt_throttling'])),
        ('machine stalls, idle', _stalls(report['machine_idle'])),
        ('machine, idle, CPUs polling', _stalls(report['machine_idle_polling'])),
        ('machine stalls, realtime', _stalls(m_rt)),
        ('four corners, lockstep', f'{four["sim_s_per_wall_s"]:.2f} x real time (goal >= 0.6), '
                                   f'{four["ratio_to_floor"]:.2f} of the four-corner floor '
                                   f'({f4["per_s"] / 1000.0:.2f} x real time)'),
    ]
    for name, text in rows:
        print(f'{name:28s} {text}')
    for d, o in report['overhead'].items():
        name = f'overhead, {d} s'
        print(f'{name:28s} {o["overhead_s"]:.2f} s of {o["total_wall_s"]:.2f} s (goal <= 1.5 s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
