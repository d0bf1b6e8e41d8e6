"""The package graph is one-way, and each layer imports only what it may.

Read from the source with ``ast`` (nothing is imported): every module's imports, resolved to
the suite's modules and packages.

* no import cycle between the suite's packages, and every package it imports is declared in
  its package.xml;
* the physics and the laws never import rclpy (not even through another module of the suite)
  nor the offline simulator;
* the offline simulator never imports rclpy;
* the contract package holds no node code (no Node, no threads, no signals, no plumbing).
"""

from __future__ import annotations

import ast
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ('ewb_msgs_py', 'ewb_runtime', 'ewb_plant', 'ewb_controller', 'ewb_vehicle',
            'ewb_sim', 'ewb_recorder', 'ewb_bringup', 'ewb_testing')
PHYSICS = ('ewb_plant.params', 'ewb_plant.model', 'ewb_plant.discretize', 'ewb_plant.simulator',
           'ewb_plant.friction', 'ewb_plant.time_table', 'ewb_plant.driver',
           'ewb_plant.actuator', 'ewb_vehicle.params', 'ewb_vehicle.tyre', 'ewb_vehicle.road',
           'ewb_vehicle.vehicle', 'ewb_vehicle.corners', 'ewb_vehicle.run',
           'ewb_vehicle.metrics', 'ewb_vehicle.spec')
LAWS = ('ewb_controller.base', 'ewb_controller.asmc', 'ewb_controller.estimator',
        'ewb_controller.reference', 'ewb_controller.full_smc', 'ewb_controller.pi_baseline',
        'ewb_controller.factory', 'ewb_controller.demand_profiles', 'ewb_controller.inputs',
        'ewb_vehicle.abs')
#: The pure per-corner steps and what they are made of: the supervision the nodes wrap and the
#: offline runner drives alike (they may use the runtime's pure parts, never rclpy).
CORES = ('ewb_plant.core', 'ewb_plant.config', 'ewb_plant.validation', 'ewb_controller.core',
         'ewb_controller.config', 'ewb_controller.player', 'ewb_runtime.faults',
         'ewb_runtime.timebase', 'ewb_runtime.status', 'ewb_runtime.guards',
         'ewb_runtime.config', 'ewb_runtime.roundtrips', 'ewb_sim.corner', 'ewb_sim.faultfig')


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (REPO / pkg / pkg).rglob('*.py'):
            rel = path.relative_to(REPO / pkg).with_suffix('')
            parts = list(rel.parts)
            if parts[-1] == '__init__':
                parts = parts[:-1]
            out['.'.join(parts)] = path
    return out


MODULES = _modules()


def imports_of(module: str) -> set[str]:
    """Absolute names imported by ``module`` (``from a.b import c`` gives a.b and a.b.c)."""
    tree = ast.parse(MODULES[module].read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                parent = module.split('.')[:len(module.split('.')) - node.level + (
                    1 if MODULES[module].name == '__init__.py' else 0)]
                base = '.'.join([*parent, base] if base else parent)
            out.add(base)
            out.update(f'{base}.{a.name}' for a in node.names)
    return out


def suite_imports(module: str) -> set[str]:
    return {m for m in imports_of(module) if m in MODULES}


def closure(module: str) -> tuple[set[str], set[str]]:
    """(suite modules reached, every import name seen) from ``module``, transitively."""
    seen, names, todo = {module}, set(), [module]
    while todo:
        m = todo.pop()
        for name in imports_of(m):
            names.add(name)
            if name in MODULES and name not in seen:
                seen.add(name)
                todo.append(name)
            parent = name.rsplit('.', 1)[0]
            if parent in MODULES and parent not in seen:     # importing a package runs it
                seen.add(parent)
                todo.append(parent)
    return seen, names


def _top(name: str) -> str:
    return name.split('.')[0]


def package_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {p: set() for p in PACKAGES}
    for m in MODULES:
        for dep in suite_imports(m):
            if _top(dep) != _top(m):
                graph[_top(m)].add(_top(dep))
    return graph


def test_the_package_graph_has_no_cycle():
    graph = package_graph()
    state: dict[str, int] = {}

    def visit(p: str, path: list[str]) -> None:
        if state.get(p) == 1:
            raise AssertionError(f'import cycle: {" -> ".join([*path, p])}')
        if state.get(p) == 2:
            return
        state[p] = 1
        for q in sorted(graph[p]):
            visit(q, [*path, p])
        state[p] = 2
    for p in PACKAGES:
        visit(p, [])


@pytest.mark.parametrize('package', PACKAGES)
def test_every_package_imported_is_declared_in_package_xml(package):
    root = ET.parse(REPO / package / 'package.xml').getroot()
    declared = {e.text for e in root if e.tag in ('exec_depend', 'depend')}
    used = package_graph()[package]
    assert used <= declared, f'{package} imports {sorted(used - declared)} undeclared'


@pytest.mark.parametrize('module', PHYSICS + LAWS)
def test_physics_and_laws_never_import_rclpy_nor_the_simulator(module):
    reached, names = closure(module)
    assert not any(_top(n) == 'rclpy' for n in names), (module, sorted(
        m for m in reached if any(_top(n) == 'rclpy' for n in imports_of(m))))
    assert not any(_top(m) in ('ewb_sim', 'ewb_runtime', 'ewb_bringup', 'ewb_recorder')
                   for m in reached), (module, sorted(reached))
    if module in LAWS:
        simulators = {'ewb_plant.simulator', 'ewb_plant.discretize'}
        assert not reached & simulators, (module, sorted(reached & simulators))


@pytest.mark.parametrize('module', CORES)
def test_the_supervision_cores_never_import_rclpy(module):
    reached, names = closure(module)
    assert not any(_top(n) == 'rclpy' for n in names), (module, sorted(
        m for m in reached if any(_top(n) == 'rclpy' for n in imports_of(m))))


def test_the_nodes_know_no_mode_and_stay_small():
    """Which mode a node runs in is its pacer's business: no node module names a mode in its
    code (a comparison with 'lockstep' or 'realtime', a ``lockstep`` flag); each node class is
    at most 150 lines."""
    modes = {'lockstep', 'realtime'}
    for module in ('ewb_plant.plant_node', 'ewb_controller.controller_node',
                   'ewb_controller.demand_node'):
        tree = ast.parse(MODULES[module].read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Compare):
                consts = {c.value for c in [node.left, *node.comparators]
                          if isinstance(c, ast.Constant)}
                assert not consts & modes, (module, node.lineno, ast.unparse(node))
            if isinstance(node, (ast.Name, ast.Attribute)):
                name = node.id if isinstance(node, ast.Name) else node.attr
                assert name not in ('lockstep', 'realtime'), (module, node.lineno)
            if isinstance(node, ast.ClassDef) and node.name.endswith('Node'):
                length = node.end_lineno - node.lineno + 1
                assert length <= 150, (module, node.name, length)


def test_the_offline_simulator_never_imports_rclpy():
    for m in MODULES:
        if _top(m) == 'ewb_sim':
            _, names = closure(m)
            assert not any(_top(n) == 'rclpy' for n in names), m


def test_the_contract_package_holds_no_node_code():
    forbidden = {'threading', 'signal', 'rclpy.node', 'rclpy.executors', 'ctypes'}
    for m in MODULES:
        if _top(m) != 'ewb_msgs_py':
            continue
        names = imports_of(m)
        assert not names & forbidden, (m, sorted(names & forbidden))
        assert not any(_top(n).startswith('ewb_') and _top(n) != 'ewb_msgs_py'
                       for n in names), m
        tree = ast.parse(MODULES[m].read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                bases = {ast.unparse(b) for b in node.bases}
                assert not bases & {'Node', 'rclpy.node.Node'}, (m, node.name)


def test_the_checks_see_a_violation():
    """The graph code itself: a known edge and a known closure."""
    assert 'ewb_plant' in package_graph()['ewb_controller']
    reached, names = closure('ewb_controller.controller_node')
    assert 'rclpy' in {_top(n) for n in names} and 'ewb_controller.asmc' in reached
