"""Faults as data: one schedule that the offline runner, the nodes and the launcher all read.

Plain Python (no rclpy). A fault is written ``[CORNER/]KIND[:ARG...]@T[+D]`` - it starts at
simulated time ``T`` (s) and lasts ``D`` s (open-ended without ``+D``); several are joined by
``;`` or given as repeated ``--fault`` options. Where each kind acts:

=========================== ============ =====================================================
kind                         acts in      what happens
=========================== ============ =====================================================
``kill:NODE``                launcher     SIGKILL of the node process (NODE: controller,
                                          plant, demand) when the run reaches T
``stop:NODE`` (needs +D)     launcher     SIGSTOP at T, SIGCONT at T + D
``rogue-voltage:V[:spoof]``  launcher     a second writer on ``ewb/motor_voltage`` answers every
                                          encoder sample in the window with V volts (under its
                                          own name, or the controller's with ``spoof``)
``rogue-demand:F[:spoof]``   launcher     a second writer on the demand, F newtons at every
                                          control period of the window
``rogue-encoder:A[:spoof]``  launcher     a second writer on ``ewb/encoder``: motor angle A rad,
                                          rate 0, at every control period of the window (under
                                          its own name, or the plant's with ``spoof``)
``lie:controller:V``         controller   the bound controller answers on time with V volts
``drop:LINK``                sender       LINK (encoder, demand) carries nothing in the window;
                             receiver     ``drop:command``: the plant ignores the commands
                                          (its driver times them out and releases)
``loss:LINK:P%``             as drop      each sample lost with probability P, drawn from a
                                          generator seeded with the schedule's seed
``nan-encoder``              plant        the encoder reads NaN
``stale-stamp:LINK``         sender       a stuck interface: the last sample before T is sent
                                          again, stamp and value (encoder, demand)
``bad-demand:F``             player       the demand carries F newtons (NaN, negative, too big)
``bad-stamp:LINK:S``         sender       one extra sample at T stamped S seconds
``clock-jump:+S``            plant        ``/clock`` says T + S once, then goes on
=========================== ============ =====================================================

Times are compared on integer nanoseconds: a sample stamped ``t`` is inside ``[T, T + D)``.
Why the link faults act where they do: in lockstep every sample a node publishes is answered
or declined, so a fault realised by the sender (or, for commands, by the receiving plant's own
input) keeps the loop paced and exact; :mod:`ewb_bringup` executes the process faults and the
foreign writers at the simulated instant and tells the waiting nodes what is no longer coming.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Iterable, Iterator

import numpy as np

__all__ = ['Fault', 'FaultError', 'parse_faults', 'format_faults', 'LinkFaults', 'NODES',
           'LINKS', 'KINDS', 'PROCESS_KINDS', 'FOREIGN_KINDS', 'for_corner',
           'clock_driven_windows', 'unawaited_demand_windows', 'in_windows', 'process_windows']

#: Nodes a process fault can hit.
NODES = ('controller', 'plant', 'demand')
#: Links a link fault can hit.
LINKS = ('encoder', 'demand', 'command')
PROCESS_KINDS = ('kill', 'stop')
FOREIGN_KINDS = ('rogue-voltage', 'rogue-demand', 'rogue-encoder')
KINDS = (*PROCESS_KINDS, *FOREIGN_KINDS, 'lie', 'drop', 'loss', 'nan-encoder', 'stale-stamp',
         'bad-demand', 'bad-stamp', 'clock-jump')
_WHEN = re.compile(r'^(?P<t>[^+]+)(?:\+(?P<d>.+))?$')
_CORNER = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')


class FaultError(ValueError):
    """A fault spec that cannot be read; the message names the spec and what is wrong."""


@dataclasses.dataclass(frozen=True)
class Fault:
    """One fault of a schedule (see the module docstring for the kinds)."""

    kind: str
    target: str                      #: the node or link it hits
    start_ns: int
    duration_ns: int | None          #: None: to the end of the run
    value: float = math.nan          #: volts, newtons, seconds or a probability (kind's unit)
    spoof: bool = False              #: a foreign writer that uses the bound writer's name
    corner: str = ''                 #: '' for a run without corner namespaces (or all corners)
    text: str = ''                   #: as written

    @property
    def start_s(self) -> float:
        return self.start_ns * 1e-9

    @property
    def end_ns(self) -> int | None:
        return None if self.duration_ns is None else self.start_ns + self.duration_ns

    def active(self, t_ns: int) -> bool:
        """Whether a sample stamped ``t_ns`` lies inside the fault's window."""
        end = self.end_ns
        return t_ns >= self.start_ns and (end is None or t_ns < end)

    def __str__(self) -> str:
        return self.text or format_faults([self])


def _seconds(text: str, what: str, spec: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise FaultError(f'fault {spec!r}: {what} {text!r} is not a number of seconds') from None
    if not (math.isfinite(value) and value >= 0.0):
        raise FaultError(f'fault {spec!r}: {what} {text!r} must be a finite time >= 0 s')
    return int(round(value * 1e9))


def _number(text: str, what: str, spec: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise FaultError(f'fault {spec!r}: {what} {text!r} is not a number') from None


def _parse_one(spec: str) -> Fault:
    text = spec.strip()
    corner = ''
    body = text
    if '/' in text.split('@', 1)[0]:
        corner, body = text.split('/', 1)
        if not _CORNER.fullmatch(corner):
            raise FaultError(f'fault {spec!r}: {corner!r} is not a corner name')
    if '@' not in body:
        raise FaultError(f'fault {spec!r}: no start time (write KIND@T or KIND@T+D)')
    what, when = body.rsplit('@', 1)
    m = _WHEN.match(when.strip())
    if m is None:
        raise FaultError(f'fault {spec!r}: {when!r} is not T or T+D')
    start = _seconds(m['t'], 'start', spec)
    duration = None if m['d'] is None else _seconds(m['d'], 'duration', spec)
    if duration == 0:
        raise FaultError(f'fault {spec!r}: a duration must be > 0 s')
    parts = what.strip().split(':')
    kind, args = parts[0], parts[1:]
    if kind not in KINDS:
        raise FaultError(f'fault {spec!r}: unknown kind {kind!r}; one of {", ".join(KINDS)}')

    def need(n: int, usage: str) -> None:
        if len(args) != n:
            raise FaultError(f'fault {spec!r}: write {usage}')

    value, spoof, target = math.nan, False, ''
    if kind in PROCESS_KINDS:
        need(1, f'{kind}:NODE@T' + ('+D' if kind == 'stop' else ''))
        target = args[0]
        if target not in NODES:
            raise FaultError(f'fault {spec!r}: node {target!r} is not one of {", ".join(NODES)}')
        if kind == 'stop' and duration is None:
            raise FaultError(f'fault {spec!r}: a stop needs its length (stop:NODE@T+D)')
    elif kind in FOREIGN_KINDS:
        if len(args) not in (1, 2) or (len(args) == 2 and args[1] != 'spoof'):
            raise FaultError(f'fault {spec!r}: write {kind}:VALUE[:spoof]@T+D')
        target = {'rogue-voltage': 'command', 'rogue-demand': 'demand'}.get(kind, 'encoder')
        value, spoof = _number(args[0], 'value', spec), len(args) == 2
        if not math.isfinite(value):
            raise FaultError(f'fault {spec!r}: a foreign writer sends finite values')
    elif kind == 'lie':
        need(2, 'lie:controller:VOLTS@T[+D]')
        if args[0] != 'controller':
            raise FaultError(f'fault {spec!r}: only the controller can lie (lie:controller:V)')
        target, value = 'command', _number(args[1], 'voltage', spec)
        if not math.isfinite(value):
            raise FaultError(f'fault {spec!r}: a lying controller still sends a finite value')
    elif kind in ('drop', 'stale-stamp'):
        need(1, f'{kind}:LINK@T[+D]')
        target = args[0]
        allowed = LINKS if kind == 'drop' else ('encoder', 'demand')
        if target not in allowed:
            raise FaultError(f'fault {spec!r}: link {target!r} is not one of '
                             f'{", ".join(allowed)}')
    elif kind == 'loss':
        need(2, 'loss:LINK:P%@T[+D]')
        target = args[0]
        if target not in LINKS:
            raise FaultError(f'fault {spec!r}: link {target!r} is not one of {", ".join(LINKS)}')
        share = args[1][:-1] if args[1].endswith('%') else args[1]
        value = _number(share, 'loss', spec) / (100.0 if args[1].endswith('%') else 1.0)
        if not 0.0 <= value <= 1.0:
            raise FaultError(f'fault {spec!r}: a loss lies in [0 %, 100 %]')
    elif kind == 'nan-encoder':
        need(0, 'nan-encoder@T[+D]')
        target = 'encoder'
    elif kind == 'bad-demand':
        need(1, 'bad-demand:NEWTONS@T[+D]')
        target, value = 'demand', _number(args[0], 'demand', spec)
    elif kind == 'bad-stamp':
        need(2, 'bad-stamp:LINK:STAMP_S@T')
        target = args[0]
        if target not in ('encoder', 'demand'):
            raise FaultError(f'fault {spec!r}: link {target!r} is not one of encoder, demand')
        value = _number(args[1], 'stamp', spec)
        if not (math.isfinite(value) and 0.0 <= value < 2**31):
            raise FaultError(f'fault {spec!r}: a stamp is a time in [0, 2^31) s (its '
                             'seconds are a 32-bit integer)')
        if duration is not None:
            raise FaultError(f'fault {spec!r}: a bad stamp is one sample (no +D)')
    elif kind == 'clock-jump':
        need(1, 'clock-jump:+SECONDS@T')
        target, value = 'clock', _number(args[0], 'jump', spec)
        if not math.isfinite(value) or value == 0.0:
            raise FaultError(f'fault {spec!r}: a clock jump is a finite, non-zero time')
        if duration is not None:
            raise FaultError(f'fault {spec!r}: a clock jump is one message (no +D)')
    return Fault(kind, target, start, duration, value, spoof, corner, text)


def parse_faults(specs: str | Iterable[str]) -> list[Fault]:
    """Faults of ``specs`` (one string with ``;`` between faults, or several strings), in
    order of start; raises :class:`FaultError` naming the first bad one."""
    items = [specs] if isinstance(specs, str) else list(specs)
    out = []
    for item in items:
        for spec in item.split(';'):
            if spec.strip():
                out.append(_parse_one(spec))
    return sorted(out, key=lambda f: f.start_ns)


def format_faults(faults: Iterable[Fault]) -> str:
    """The schedule as one string ``parse_faults`` reads back (what a node parameter holds)."""
    out = []
    for f in faults:
        if f.text:
            out.append(f.text)
            continue
        args = {'kill': [f.target], 'stop': [f.target], 'lie': ['controller', repr(f.value)],
                'rogue-voltage': [repr(f.value)], 'rogue-demand': [repr(f.value)],
                'rogue-encoder': [repr(f.value)],
                'drop': [f.target], 'stale-stamp': [f.target],
                'loss': [f.target, f'{100.0 * f.value!r}%'], 'nan-encoder': [],
                'bad-demand': [repr(f.value)], 'bad-stamp': [f.target, repr(f.value)],
                'clock-jump': [f'{f.value:+}']}[f.kind]
        if f.spoof:
            args.append('spoof')
        when = _fmt_s(f.start_ns) + ('' if f.duration_ns is None
                                     else f'+{_fmt_s(f.duration_ns)}')
        out.append(f'{f.corner + "/" if f.corner else ""}{":".join([f.kind, *args])}@{when}')
    return ';'.join(out)


def _fmt_s(t_ns: int) -> str:
    """Nanoseconds as seconds, as short as they read back exactly."""
    return f'{t_ns // 10**9}.{t_ns % 10**9:09d}'.rstrip('0').rstrip('.')


def for_corner(faults: Iterable[Fault], corner: str) -> list[Fault]:
    """The faults that hit ``corner`` (those without a corner hit every corner)."""
    return [f for f in faults if f.corner in ('', corner)]


class LinkFaults:
    """What the link faults of one link do to its samples, by stamp (a sender's or receiving
    plant's port). Deterministic: a loss is drawn once per sample index, in index order, from
    a PCG64 generator seeded with ``(seed, the fault's position in the schedule)``.

    Parameters
    ----------
    faults : iterable of Fault
        The schedule (any kinds; only those on ``link`` are kept).
    link : str
        ``encoder``, ``demand`` or ``command``.
    period_ns : int
        The link's sample period (losses are drawn per period index).
    seed : int
        The schedule's seed.
    """

    def __init__(self, faults: Iterable[Fault], link: str, period_ns: int, seed: int = 0
                 ) -> None:
        self.link = link
        self.period_ns = int(period_ns)
        self.faults = [f for f in faults if f.target == link or
                       (link == 'encoder' and f.kind == 'nan-encoder')]
        self._draws: dict[int, tuple[np.random.Generator, list[bool]]] = {}
        for i, f in enumerate(self.faults):
            if f.kind == 'loss':
                self._draws[i] = (np.random.Generator(np.random.PCG64([int(seed), i])), [])

    def __bool__(self) -> bool:
        return bool(self.faults)

    def _lost(self, i: int, f: Fault, t_ns: int) -> bool:
        gen, drawn = self._draws[i]
        k = (t_ns - f.start_ns) // self.period_ns
        while len(drawn) <= k:
            drawn.append(bool(gen.random() < f.value))
        return drawn[k]

    def dropped(self, t_ns: int) -> bool:
        """The sample stamped ``t_ns`` never arrives (drop, or lost)."""
        for i, f in enumerate(self.faults):
            if f.active(t_ns) and (f.kind == 'drop' or (f.kind == 'loss' and
                                                         self._lost(i, f, t_ns))):
                return True
        return False

    def active(self, kind: str, t_ns: int) -> Fault | None:
        """The first fault of ``kind`` active at ``t_ns``."""
        for f in self.faults:
            if f.kind == kind and f.active(t_ns):
                return f
        return None

    def extra_stamps(self, t_ns: int, period_ns: int) -> Iterator[int]:
        """Bad-stamp samples sent with the sample at ``t_ns`` (the period that holds T)."""
        for f in self.faults:
            if f.kind == 'bad-stamp' and f.start_ns <= t_ns < f.start_ns + period_ns:
                yield int(round(f.value * 1e9))

    def longest_loss_run(self, t_end_ns: int) -> tuple[int, int]:
        """(the longest run of consecutive lost periods up to ``t_end_ns``, where it starts ns):
        a lockstep reader waits for a later sample to know one was lost."""
        best, best_at, run, run_at = 0, 0, 0, 0
        for k in range(0, t_end_ns // self.period_ns + 1):
            t = k * self.period_ns
            if self.dropped(t) and any(f.kind == 'loss' and f.active(t) for f in self.faults):
                run_at = t if run == 0 else run_at
                run += 1
                if run > best:
                    best, best_at = run, run_at
            else:
                run = 0
        return best, best_at


def clock_driven_windows(faults: Iterable[Fault]) -> list[tuple[int, int | None]]:
    """Windows ``[start, end)`` (ns; end None: to the end) in which a lockstep controller's
    time follows ``/clock`` rather than its encoder's stamps: while the encoder sends nothing
    (dropped, or its plant killed) or nothing with a stamp that moves on (stuck), simulated
    time still passes, and the controller must find the silence in it."""
    out: list[tuple[int, int | None]] = []
    for f in faults:
        if (f.kind in ('drop', 'stale-stamp') and f.target == 'encoder') or \
                (f.kind == 'kill' and f.target == 'plant'):
            out.append((f.start_ns, f.end_ns))
    return out


def unawaited_demand_windows(faults: Iterable[Fault]) -> list[tuple[int, int | None]]:
    """Windows in which a lockstep controller must not wait for its demand: its player is
    dead, stopped, stuck or its link dropped - no demand stamped inside will come in time."""
    out: list[tuple[int, int | None]] = []
    for f in faults:
        if (f.kind in ('kill', 'stop') and f.target == 'demand') or \
                (f.kind in ('drop', 'stale-stamp') and f.target == 'demand'):
            out.append((f.start_ns, f.end_ns))
    return out


def in_windows(windows: Iterable[tuple[int, int | None]], t_ns: int) -> bool:
    return any(a <= t_ns and (b is None or t_ns < b) for a, b in windows)


def process_windows(faults: Iterable[Fault], node: str
                    ) -> tuple[int | None, list[tuple[int, int]]]:
    """When ``node`` is killed (the earliest kill, ns; None: never) and the windows
    ``[start, end)`` (ns) in which it is stopped: what an offline loop needs to act as the
    launcher does."""
    kill = None
    stops = []
    for f in faults:
        if f.target != node:
            continue
        if f.kind == 'kill':
            kill = f.start_ns if kill is None else min(kill, f.start_ns)
        elif f.kind == 'stop' and f.end_ns is not None:
            stops.append((f.start_ns, f.end_ns))
    return kill, sorted(stops)
