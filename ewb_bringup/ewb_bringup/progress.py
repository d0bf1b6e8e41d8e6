"""Progress of a run on a terminal: simulated time, real-time factor, late periods so far.

``ewb-bringup``'s run loop calls :class:`Progress` about every 20 ms with the plants' latest
diagnostics values (each plant reports once a second). On a terminal it redraws one line
(``\\r``) at most every ``min_interval_s``; when the stream is not a terminal (a pipe, a file,
CI) it writes nothing at all, so logs and captured output stay clean.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any, TextIO

__all__ = ['Progress', 'progress_line']


def _number(values: dict[str, Any], key: str) -> float:
    try:
        return float(values[key])
    except (KeyError, TypeError, ValueError):
        return math.nan


def progress_line(plants: dict[str, dict[str, Any]], duration_s: float | None = None) -> str:
    """The status line for the plants' latest values (``sim_time_s``, ``run_wall_s``,
    ``late``, ``steps``, as each plant publishes them); '' before any plant has reported.

    With several corners the simulated time is the slowest corner's, the real-time factor is
    taken from that corner's own wall time, and late periods are summed.
    """
    if not plants:
        return ''
    def sim_of(values: dict[str, Any]) -> float:
        s = _number(values, 'sim_time_s')
        return s if math.isfinite(s) else math.inf
    slowest = min(plants.values(), key=sim_of)
    sim = _number(slowest, 'sim_time_s')
    if not math.isfinite(sim):
        return ''
    wall = _number(slowest, 'run_wall_s')
    late = sum(int(n) for n in (_number(v, 'late') for v in plants.values()) if math.isfinite(n))
    steps = sum(int(n) for n in (_number(v, 'steps') for v in plants.values())
                if math.isfinite(n))
    of = f' / {duration_s:g} s' if duration_s else ''
    rtf = f'{sim / wall:5.2f}x real time' if wall > 0 else '  ---x real time'
    share = f' ({100.0 * late / steps:.1f} %)' if steps else ''
    return f'sim {sim:8.3f} s{of}  {rtf}  late periods {late}/{steps}{share}'


class Progress:
    """The ``progress`` callback of :func:`ewb_bringup.run.run_scenario` (see module docstring).

    Parameters
    ----------
    stream : text stream
        Where to draw (stdout); nothing is drawn unless ``stream.isatty()``.
    duration_s : float, optional
        The run's simulated duration, shown as the goal.
    min_interval_s : float
        Redraw at most this often, s.
    """

    def __init__(self, stream: TextIO | None = None, duration_s: float | None = None,
                 min_interval_s: float = 0.2) -> None:
        self.stream = stream if stream is not None else sys.stdout
        try:
            self.enabled = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            self.enabled = False
        self.duration_s = duration_s
        self.min_interval_s = min_interval_s
        self._last_draw = -math.inf
        self._width = 0
        self._line = ''

    def __call__(self, info: dict[str, Any]) -> None:
        """``info``: ``{'wall_s': ..., 'plants': {name: values}}``; ``{'done': True}`` ends
        the line (the run's own output follows)."""
        if not self.enabled:
            return
        if info.get('done'):
            self.close()
            return
        now = time.monotonic()
        if now - self._last_draw < self.min_interval_s:
            return
        line = progress_line(info.get('plants', {}), self.duration_s)
        if not line or line == self._line:
            return
        self._last_draw = now
        self._line = line
        pad = ' ' * max(0, self._width - len(line))
        self._width = len(line)
        self.stream.write(f'\r{line}{pad}')
        self.stream.flush()

    def close(self) -> None:
        """End the line (before the run's own output follows)."""
        if self.enabled and self._width:
            self.stream.write('\n')
            self.stream.flush()
            self._width = 0
