"""Test support for the ROS tests beyond the public harness (``ewb_testing``, whose probe and
node process the tests use as any user would): orphan checks by session, the CPU latency
request, a node paused mid-run, parameters set and read through another node's services."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

BIN = Path(sys.executable).parent


def _processes():
    """(pid, /proc/<pid> entry) of every process but this one."""
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            yield int(entry.name), entry


def stat_fields(pid: int) -> list[str]:
    """``/proc/PID/stat`` after the command name: state first, then ppid, pgrp, ... (OSError
    if the process is gone)."""
    return open(f'/proc/{pid}/stat').read().rsplit(')', 1)[1].split()


def processes_in_groups(groups: set[int]) -> list[int]:
    """Live processes whose process group is one of ``groups``."""
    found = []
    for pid, _ in _processes():
        try:
            if os.getpgid(pid) in groups:
                found.append(pid)
        except ProcessLookupError:
            continue
    return found


def ros_processes_of_this_session() -> list[int]:
    """PIDs of live processes carrying this test session's ROS_DOMAIN_ID (orphan check)."""
    mine = f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}'.encode()
    found = []
    for pid, entry in _processes():
        try:
            env = (entry / 'environ').read_bytes().split(b'\0')
            state = stat_fields(pid)[0]
        except OSError:
            continue
        if mine in env and state != 'Z':
            found.append(pid)
    return found


def holds_cpu_latency_request(pid: int) -> bool:
    """Whether process ``pid`` has the PM QoS device open (its CPU latency request): by the
    process, not by the kernel's aggregate, which any other holder would set."""
    try:
        fds = list(Path(f'/proc/{pid}/fd').iterdir())
    except OSError:
        return False
    for fd in fds:
        try:
            if os.readlink(fd) == '/dev/cpu_dma_latency':
                return True
        except OSError:
            continue
    return False


# The node processes an ewb-bringup started, by node name (shared with the long-run bench).
from ewb_bringup.processes import node_children  # noqa: E402,F401
from ewb_testing.probe import (NodeProcess, Probe, all_finite, floats_of,  # noqa: E402,F401
                               status_values)


def pause_node_during_run(proc: subprocess.Popen, node: str, at_sim_s: float,
                          until_sim_s: float,
                          timeout: float = 300.0) -> tuple[str, str, float, float]:
    """SIGSTOP the node process ``node`` of an ``ewb-bringup`` run (``proc``) once /clock has
    passed ``at_sim_s``, SIGCONT it once /clock has passed ``until_sim_s`` (simulated, as this
    VM stops processes by itself), and wait for the run to end. Returns its stdout, stderr and
    the simulated times of the stop and the resumption. Needs rclpy initialised (the ``ros``
    fixture). Timed by the run's own clock: the pause lies inside the run by construction."""
    from ewb_msgs_py import interface as ifc
    clock = Probe([ifc.CLOCK])
    try:
        deadline = time.monotonic() + 120.0
        while node not in node_children(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        pid = node_children(proc.pid)[node]

        def sim_s() -> float:
            msgs = clock.messages(ifc.CLOCK)
            return msgs[-1][1].clock.sec + 1e-9 * msgs[-1][1].clock.nanosec if msgs else -1.0

        def wait_until(t_s: float) -> float:
            while sim_s() < t_s and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.002)
            assert proc.poll() is None, f'the run ended before {t_s} s'
            return sim_s()
        stopped = wait_until(at_sim_s)
        os.kill(pid, signal.SIGSTOP)
        try:
            resumed = wait_until(until_sim_s)
        finally:
            os.kill(pid, signal.SIGCONT)
        out, err = proc.communicate(timeout=timeout)
    finally:
        clock.close()
        if proc.poll() is None:
            proc.kill()
    return out, err, stopped, resumed


def set_parameters(node_name: str, values: dict[str, Any], timeout: float = 10.0):
    """Set parameters on another node through its service; returns the SetParametersResult list."""
    import rclpy
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    node = rclpy.create_node(f'ewb_test_params_{os.getpid()}_{int(time.monotonic() * 1e6)}')
    try:
        client = node.create_client(SetParameters, f'/{node_name.strip("/")}/set_parameters')
        assert client.wait_for_service(timeout_sec=timeout), f'{node_name} has no parameters'
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        future = client.call_async(req)
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
        assert future.done(), 'set_parameters did not answer'
        return future.result().results
    finally:
        node.destroy_node()


def get_parameters(node_name: str, names: list[str], timeout: float = 10.0) -> dict[str, Any]:
    import rclpy
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    node = rclpy.create_node(f'ewb_test_getp_{os.getpid()}_{int(time.monotonic() * 1e6)}')
    try:
        client = node.create_client(GetParameters, f'/{node_name.strip("/")}/get_parameters')
        assert client.wait_for_service(timeout_sec=timeout)
        future = client.call_async(GetParameters.Request(names=names))
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
        return {n: parameter_value_to_python(v) for n, v in zip(names, future.result().values)}
    finally:
        node.destroy_node()
