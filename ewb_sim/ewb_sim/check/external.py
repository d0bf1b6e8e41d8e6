"""An external law: a controller node the user starts, scored through ``ewb-bringup``.

Every case the check runs is one ``ewb-bringup --controller external[:NODE_FQN]`` run in
lockstep (everything but the controller; it waits for a writer on ``ewb/motor_voltage`` that
answers the encoder), deterministic like the offline loop. The node serves the runs one after
the other, so it has to begin afresh at each run's end-of-run marker (an encoder sample without
a position): forget the demands and samples of the run, and start a new voltage writer, whose
transient-local history would otherwise answer the next run's samples with the last run's
voltages. The trace, with the energy of each step, is read back from the run's bag; a NaN the
node publishes reaches the plant, which refuses it, and is counted from the bag.
"""

from __future__ import annotations

import dataclasses
import math
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any, Iterator

from ewb_sim.metrics import Trace
from ewb_sim.spec import SpecError

__all__ = ['check_external', 'run_external', 'bringup_command', 'ExternalRun',
           'ExternalRunError', 'RUN_TIMEOUT_S']

#: Wall time one lockstep run may take, the wait for the node included, s (the longest case,
#: 2.8 s simulated, takes about 10 s on two busy cores).
RUN_TIMEOUT_S = 60.0
#: How long a node of the run waits for the external node's answer (or anything else a period
#: awaits) before it goes on without it, s. The suite's own runs wait 120 s, so that a loaded
#: host is never the reason; here a node that never answers a case (a sample it holds back for
#: good) is what is being looked for, and a healthy one answers within milliseconds.
PATIENCE_S = 3.0


class ExternalRunError(RuntimeError):
    """A run of the external node did not complete: the check cannot score it."""


@dataclasses.dataclass
class ExternalRun:
    trace: Trace
    non_finite_commands: int
    out: Path


def _bringup() -> str:
    local = Path(sys.executable).parent / 'ewb-bringup'
    return str(local) if local.exists() else (shutil.which('ewb-bringup') or '')


def check_external(law: Any) -> None:
    """Raise :class:`SpecError` if an external law cannot be scored here."""
    if not _bringup():
        raise SpecError(f'--controller={law.controller!r}: an external controller runs '
                        'through ewb-bringup, which is not installed')
    from ewb_sim.spec import external_controller
    external_controller(law.controller)          # a node name that is none: SpecError


def _arguments(law: Any, spec: Any, out: str) -> list[str]:
    """``ewb-bringup``'s arguments for ``spec``: ``ewb-sim run``'s own (the launcher shares
    them), the node in place of the law."""
    from ewb_sim.sweep import command_for_spec
    args = shlex.split(command_for_spec(spec, out))[2:]
    args[args.index('--controller') + 1] = law.controller
    return ['--mode', 'lockstep', '--lockstep-patience', repr(PATIENCE_S), *args]


def bringup_command(law: Any, spec: Any, out: str) -> str:
    """The command that reruns ``spec`` against the node (started as for the check)."""
    return shlex.join(['ewb-bringup', *_arguments(law, spec, out)])


def _next_dir(root: Path) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    return root / f'run{sum(1 for _ in root.iterdir()):03d}'


def _bag_messages(bag: Path) -> Iterator[tuple[str, bytes]]:
    """(topic, CDR bytes) of every message of a rosbag2 MCAP directory, file by file in
    write order. Read with the MCAP library itself: the recorder's package (ewb-bag's
    reader) depends on this one."""
    from mcap.reader import make_reader
    files = sorted(bag.glob('*.mcap'), key=lambda f: int(f.stem.rsplit('_', 1)[-1])
                   if f.stem.rsplit('_', 1)[-1].isdigit() else -1)
    for path in files:
        with open(path, 'rb') as fh:
            for _, channel, message in make_reader(fh).iter_messages(log_time_order=False):
                yield channel.topic, bytes(message.data)


def run_external(law: Any, spec: Any, out: Path) -> ExternalRun:
    """One lockstep run of ``spec`` against the node; its outputs in ``out/external/runNNN``.

    Raises
    ------
    ExternalRunError
        The run failed (the node did not answer, a node died, the run timed out) or one of
        its lockstep waits gave up (then its figures would hang on the wall clock).
    """
    from ewb_msgs_py import cdr
    from ewb_msgs_py import names as ifc    # the names alone: no rclpy offline
    from ewb_sim.trace import traces_from_messages
    directory = _next_dir(out / 'external')
    bag = directory / 'bag'
    command = [_bringup(), *_arguments(law, spec, str(directory)), '--overwrite', '--no-plot',
               '--timeout', repr(RUN_TIMEOUT_S), '--record', str(bag)]
    res = subprocess.run(command, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                         timeout=RUN_TIMEOUT_S + 60.0)
    if res.returncode != 0:
        said = [ln for ln in res.stderr.strip().splitlines() if ln.strip()]
        raise ExternalRunError(f'ewb-bringup exited {res.returncode} ('
                               f'{said[-1] if said else "no message"}); its outputs: '
                               f'{directory}; rerun: {bringup_command(law, spec, str(directory))}')
    gave_up = [ln.strip() for log in sorted(directory.glob('*.log'))
               for ln in log.read_text(errors='replace').splitlines()
               if 'going on without it' in ln]
    if gave_up:
        raise ExternalRunError(f'a lockstep wait gave up ({gave_up[0]}): the run depends on '
                               f'the wall clock; its outputs: {directory}')
    voltage_topic = ifc.topic_in('', ifc.MOTOR_VOLTAGE)
    non_finite = 0
    messages = []
    for topic, data in _bag_messages(bag):
        messages.append((topic, data))
        if topic == voltage_topic and not math.isfinite(cdr.decode_vector3(data)[2]):
            non_finite += 1
    trace = traces_from_messages(messages, spec.scenario().steps).get('')
    if trace is None or not len(trace.t):
        raise ExternalRunError(f'no complete control period in the bag {bag}')
    return ExternalRun(trace, non_finite, directory)
