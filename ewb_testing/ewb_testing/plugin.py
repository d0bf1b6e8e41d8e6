"""The pytest fixtures of ``ewb_testing`` (registered by its ``pytest11`` entry point).

========================= ==============================================================
fixture                    what it gives a test
========================= ==============================================================
``ewb_domain``             a DDS domain id no other test on this host uses meanwhile
``ewb_run``                ``ewb_run(*args)``: a scenario through the nodes on that domain
                           (:func:`ewb_testing.bringup`), a :class:`~ewb_testing.Run`
``ewb_offline``            ``ewb_offline(*args)``: the same scenario offline
``ewb_probe``              ``ewb_probe(topics)``: a :class:`~ewb_testing.Probe` on that domain
``ewb_node``               ``ewb_node(name, executable, params)``: one node as a process on
                           that domain, stopped (and its exit code checked) at the end
``ewb_lossy_link``         a :class:`~ewb_testing.LossyLink` (skipped where it cannot be made)
========================= ==============================================================

Every test gets its own directory (pytest's ``tmp_path``) and its own domain, so tests run in
parallel (``pytest -n``) without seeing each other's nodes.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest

from ewb_testing.domains import private_domain
from ewb_testing.netns import LinkUnavailable, LossyLink
from ewb_testing.probe import NodeProcess, Probe
from ewb_testing.runs import Run, bringup, offline


def pytest_configure(config: Any) -> None:
    # Discovery on this host only, and the suite's middleware settings for the test process's
    # own participants (a probe finds a node within 0.25 s, not 3 s).
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    from ewb_runtime.middleware import choose_middleware
    choose_middleware()


@pytest.fixture
def ewb_domain() -> Iterator[int]:
    with private_domain() as domain:
        yield domain


@pytest.fixture
def ewb_run(tmp_path: Path, ewb_domain: int) -> Callable[..., Run]:
    count = [0]

    def run(*args: str, name: str | None = None, timeout: float = 300.0,
            env: dict[str, str] | None = None) -> Run:
        count[0] += 1
        return bringup(tmp_path / (name or f'ros{count[0]}'), *args, domain=ewb_domain,
                       timeout=timeout, env=env)
    return run


@pytest.fixture
def ewb_offline(tmp_path: Path) -> Callable[..., Run]:
    count = [0]

    def run(*args: str, name: str | None = None, env: dict[str, str] | None = None) -> Run:
        count[0] += 1
        return offline(tmp_path / (name or f'offline{count[0]}'), *args, env=env)
    return run


@pytest.fixture
def ewb_context(ewb_domain: int) -> Iterator[Any]:
    """An rclpy context of this test's own, on its domain."""
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ewb_domain)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture
def ewb_probe(ewb_context: Any) -> Iterator[Callable[..., Probe]]:
    probes: list[Probe] = []

    def make(topics: Any) -> Probe:
        probe = Probe(topics, context=ewb_context)
        probes.append(probe)
        return probe
    yield make
    for p in probes:
        p.close()


@pytest.fixture
def ewb_node(tmp_path: Path, ewb_domain: int) -> Iterator[Callable[..., NodeProcess]]:
    nodes: list[NodeProcess] = []

    def make(name: str, executable: str, params: dict[str, Any] | None = None,
             **kw: Any) -> NodeProcess:
        env = {'ROS_DOMAIN_ID': str(ewb_domain), **kw.pop('extra_env', {})}
        node = NodeProcess(name, executable, params or {}, tmp_path, extra_env=env, **kw)
        nodes.append(node)
        return node
    yield make
    codes = {n.name: n.stop() for n in nodes}
    bad = {n: c for n, c in codes.items() if c not in (0, -9)}
    assert not bad, f'nodes ended abnormally: {bad}'


@pytest.fixture
def ewb_lossy_link() -> Iterator[LossyLink]:
    try:
        link = LossyLink()
        with link:
            yield link
    except LinkUnavailable as exc:
        pytest.skip(f'no lossy link here: {exc}')
