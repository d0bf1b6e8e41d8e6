"""The node processes of a scenario: found as ``ros2 run`` finds them, started together,
watched, and stopped in order on every path out (no orphans).

``ros2 run PKG EXE`` looks the package up in the ament index (``share/ament_index/
resource_index/packages/PKG`` under a prefix of ``AMENT_PREFIX_PATH``) and runs
``<prefix>/lib/PKG/EXE``. ros2cli is not installable here, so :func:`find_executable` does the
same lookup; in a venv (no AMENT_PREFIX_PATH) the venv itself is the prefix - ``make setup``
puts each package's executables under ``.venv/lib/PKG/`` for that.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import IO, Any

__all__ = ['find_executable', 'NodeProcesses', 'describe_exit', 'node_children',
           'NODE_EXECUTABLES']

#: How long a node gets for each stop signal before the next, stronger one (SIGINT: longer than
#: a node's output flush, ewb_runtime.node.FLUSH_TIMEOUT_S).
STOP_GRACE_S = (5.0, 2.0, 2.0)
PARENT_PID_ENV = 'EWB_PARENT_PID'      # ewb_runtime.process reads it


def prefixes() -> list[Path]:
    out = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if Path(sys.prefix) not in out:
        out.append(Path(sys.prefix))
    return out


def find_executable(package: str, executable: str) -> Path:
    """``<prefix>/lib/<package>/<executable>`` of the first prefix that has the package."""
    for prefix in prefixes():
        if (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / package).is_file():
            path = prefix / 'lib' / package / executable
            if path.is_file() and os.access(path, os.X_OK):
                return path
            raise FileNotFoundError(f'package {package} (prefix {prefix}) has no executable '
                                    f'{executable!r} under lib/{package}/')
    raise FileNotFoundError(f'package {package!r} is not in the ament index of '
                            f'{os.pathsep.join(map(str, prefixes()))}')


def describe_exit(code: int | None) -> str:
    if code is None:
        return 'running'
    if code < 0:
        try:
            return f'killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    return f'exit code {code}'


class NodeProcesses:
    """Named node processes, each in its own session (a terminal Ctrl-C reaches the launcher
    alone, which stops them in order), each told to stop if the launcher dies."""

    def __init__(self, log_dir: Path | None) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: list[IO[Any]] = []

    def start(self, name: str, argv: list[str]) -> None:
        out: Any = subprocess.DEVNULL
        if self.log_dir is not None:
            out = open(self.log_dir / f'{name}.log', 'wb')
            self._logs.append(out)
        env = dict(os.environ, **{PARENT_PID_ENV: str(os.getpid())})
        self.procs[name] = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out,
                                            stderr=subprocess.STDOUT, start_new_session=True,
                                            env=env)

    def log_path(self, name: str) -> Path | None:
        return self.log_dir / f'{name}.log' if self.log_dir is not None else None

    def dead(self) -> list[tuple[str, int]]:
        return [(n, p.returncode) for n, p in self.procs.items() if p.poll() is not None]

    def signal(self, name: str, sig: int) -> None:
        """``sig`` to the node's process group (a fault the launcher injects)."""
        try:
            os.killpg(self.procs[name].pid, sig)
        except ProcessLookupError:
            pass

    def wait(self, name: str, timeout_s: float) -> int:
        return self.procs[name].wait(timeout_s)

    def wait_stopped(self, name: str, timeout_s: float) -> None:
        """Until the node's process is stopped (its state in /proc), or gone."""
        pid = self.procs[name].pid
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
            except OSError:
                return
            if state in ('T', 't'):
                return
            if time.monotonic() > deadline:
                raise RuntimeError(f'{name} did not stop within {timeout_s:g} s')
            time.sleep(0.001)

    def stop(self, groups: list[list[str]]) -> dict[str, int | None]:
        """Stop the named groups in order (SIGINT, SIGTERM, SIGKILL), then everything left."""
        done: set[str] = set()
        for group in [*groups, list(self.procs)]:
            names = [n for n in group if n in self.procs and n not in done]
            self._stop([self.procs[n] for n in names])
            done.update(names)
        for p in self.procs.values():
            # Whatever the node left in its group (the ROS wheels re-exec the interpreter).
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        for f in self._logs:
            f.close()
        return {n: p.returncode for n, p in self.procs.items()}

    @staticmethod
    def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
        for sig, grace in zip((signal.SIGINT, signal.SIGTERM, signal.SIGKILL), STOP_GRACE_S):
            alive = [p for p in procs if p.poll() is None]
            if not alive:
                return
            for p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + grace
            for p in alive:
                try:
                    p.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass


#: The node executables ewb-bringup starts (``ros2 run`` names).
NODE_EXECUTABLES = ('plant', 'controller', 'demand', 'recorder', 'clock', 'live', 'vehicle',
                    'abs')


def node_children(pid: int) -> dict[str, int]:
    """The EWB node processes whose parent is ``pid``, by node name (plant, controller, ...).

    Read from /proc, not ``ps``: ``ps`` cuts its ``args`` column to $COLUMNS when that is set,
    and a long checkout path then hides the script name.
    """
    found = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        child = int(entry.name)
        try:
            ppid = int((entry / 'stat').read_text().rsplit(')', 1)[1].split()[1])
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
        except (OSError, IndexError, ValueError):
            continue
        if ppid != pid:
            continue
        for arg in argv:
            name = Path(arg.decode(errors='replace')).name
            # A child between fork and exec still shows the launcher's own command line.
            if name.startswith('ewb-') and name != 'ewb-bringup':
                name = name[len('ewb-'):]
            if name in NODE_EXECUTABLES:
                ns = next((a.decode().split('__ns:=/')[1] for a in argv
                           if a.startswith(b'__ns:=/')), '')
                found[f'{ns}_{name}' if ns else name] = child
                break
    return found
