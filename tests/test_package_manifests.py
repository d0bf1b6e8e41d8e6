"""package.xml against the code: every third-party import is declared under a rosdep key that
exists, or listed below as having none (then requirements.txt must pin it).

The keys were checked against ros/rosdistro (jazzy/distribution.yaml, rosdep/base.yaml,
rosdep/python.yaml at commit 8468e88); rosdep itself is not installable here, so the set is
kept in this file and a new dependency needs a deliberate entry.
"""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET

import pytest

from test_architecture import PACKAGES, REPO

#: import name -> rosdep key (ROS packages are their own key).
ROSDEP_KEY = {
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib', 'mcap': 'mcap-ros2-support',
    'mcap_ros2': 'mcap-ros2-support', 'pytest': 'python3-pytest',
    'websockets': 'python3-websockets', 'rosbags': 'python3-rosbags-pip',
}
#: Jazzy packages that rosdep resolves from distribution.yaml.
ROS_PACKAGES = {'rclpy', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs', 'std_srvs',
                'sensor_msgs', 'geometry_msgs', 'diagnostic_msgs', 'rosgraph_msgs'}
#: Keys verified to exist in rosdistro at the commit above.
KNOWN_KEYS = set(ROSDEP_KEY.values()) | ROS_PACKAGES
#: Imports with no rosdep key at all: pip only, pinned in requirements.txt (README says so).
NO_KEY = {'distributed': 'distributed', 'dask': 'dask', 'pyarrow': 'pyarrow',
          'foxglove': 'foxglove-sdk', 'zstandard': 'zstandard', 'lz4': 'lz4'}


def _type_checking_only(tree: ast.AST) -> set[int]:
    """Nodes under ``if TYPE_CHECKING:``: the type checker reads them, an install never runs
    them, so they need no run dependency."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, 'id', None) == 'TYPE_CHECKING':
            skip |= {id(sub) for stmt in node.body for sub in ast.walk(stmt)}
    return skip


def _imports(pkg: str) -> set[str]:
    mods: set[str] = set()
    for path in (REPO / pkg / pkg).rglob('*.py'):
        tree = ast.parse(path.read_text())
        skip = _type_checking_only(tree)
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.Import):
                mods |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                mods.add(node.module.split('.')[0])
    return {m for m in mods if m not in sys.stdlib_module_names and m not in PACKAGES}


def _declared(pkg: str) -> dict[str, set[str]]:
    root = ET.parse(REPO / pkg / 'package.xml').getroot()
    out: dict[str, set[str]] = {}
    for tag in ('depend', 'exec_depend', 'build_depend', 'test_depend', 'buildtool_depend'):
        out[tag] = {e.text.strip() for e in root.findall(tag) if e.text}
    return out


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_import_is_declared(pkg):
    declared = _declared(pkg)
    run = declared['depend'] | declared['exec_depend']
    missing = []
    for mod in sorted(_imports(pkg)):
        if mod in NO_KEY:
            continue
        key = ROSDEP_KEY.get(mod, mod)
        if key not in run:
            missing.append(f'{mod} (key {key})')
    assert not missing, f'{pkg}/package.xml does not declare: {", ".join(missing)}'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_declared_key_exists(pkg):
    declared = set().union(*_declared(pkg).values())
    unknown = sorted(k for k in declared if k not in KNOWN_KEYS and k not in PACKAGES
                     and k != 'ament_python')
    assert not unknown, f'{pkg}/package.xml: no such rosdep key: {unknown}'


def test_pip_only_imports_are_pinned():
    pinned = {re.split(r'[=<>]', line)[0].strip().lower()
              for line in (REPO / 'requirements.txt').read_text().splitlines()
              if line.strip() and not line.startswith('#')}
    used = set().union(*(_imports(p) for p in PACKAGES))
    for mod, dist in NO_KEY.items():
        if mod in used or mod == 'dask':
            assert dist in pinned, f'{mod} is imported but {dist} is not in requirements.txt'


def test_the_check_sees_a_missing_declaration(tmp_path, monkeypatch):
    # The check itself: yaml removed from a manifest is reported by name.
    import test_package_manifests as me
    xml = (REPO / 'ewb_plant' / 'package.xml').read_text()
    fake = tmp_path / 'ewb_plant'
    (fake / 'ewb_plant').mkdir(parents=True)
    (fake / 'ewb_plant' / 'x.py').write_text('import yaml\n')
    (fake / 'package.xml').write_text(xml.replace('<exec_depend>python3-yaml</exec_depend>', ''))
    monkeypatch.setattr(me, 'REPO', tmp_path)
    with pytest.raises(AssertionError, match='yaml'):
        test_every_import_is_declared('ewb_plant')


def test_type_checking_imports_need_no_run_dependency(tmp_path, monkeypatch):
    # An import the type checker alone reads is not a run dependency; one beside it still is.
    import test_package_manifests as me
    xml = (REPO / 'ewb_plant' / 'package.xml').read_text()
    fake = tmp_path / 'ewb_plant'
    (fake / 'ewb_plant').mkdir(parents=True)
    (fake / 'ewb_plant' / 'x.py').write_text(
        'from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import typing_extensions\n'
        'else:\n    import yaml\n')
    (fake / 'package.xml').write_text(xml.replace('<exec_depend>python3-yaml</exec_depend>', ''))
    monkeypatch.setattr(me, 'REPO', tmp_path)
    assert me._imports('ewb_plant') == {'yaml'}
