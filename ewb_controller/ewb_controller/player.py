"""The demand player's output as a pure function of the period: the profile through its port.

Plain Python (no rclpy): the demand node publishes what :meth:`DemandPlayer.samples` gives for
each period of its grid, the offline runner feeds the same samples to the controller. The
player's own output faults of the schedule act here, by the period's time: a dropped or lost
sample is not sent, a stuck player sends its last sample before the fault again (stamp and
value), a bad value replaces the demand, a bad stamp adds one extra sample.
"""

from __future__ import annotations

from typing import Callable, Iterable

from ewb_runtime.faults import Fault, LinkFaults

__all__ = ['DemandPlayer']


class DemandPlayer:
    """Samples of a demand profile on a period grid (see the module docstring).

    Parameters
    ----------
    profile : callable
        The demand in N at a time in s (``parse_demand_profile`` of the demand profiles).
    period_s : float
        The grid.
    faults : iterable of Fault
        The schedule (the ``demand`` link's sender faults are kept).
    seed : int
        The schedule's seed.
    """

    def __init__(self, profile: Callable[[float], float], period_s: float,
                 faults: Iterable[Fault] = (), seed: int = 0) -> None:
        self.profile = profile
        self.period_ns = int(round(period_s * 1e9))
        self.port = LinkFaults(faults, 'demand', self.period_ns, seed)
        self._last: tuple[int, float] | None = None
        self._stuck: tuple[int, float] | None = None
        #: What the port did: samples not sent, sent again, with a bad value, extra.
        self.counts = {'dropped_samples': 0, 'repeated_samples': 0, 'bad_samples': 0,
                       'extra_samples': 0, 'clock_jumps': 0}

    def samples(self, t_ns: int, wire_ns: int | None = None) -> list[tuple[int, float]]:
        """``(wire stamp ns, demand N)`` to send for the period at grid time ``t_ns``; a normal
        sample goes out stamped ``wire_ns`` (t_ns in simulated time, the wall clock in
        realtime)."""
        value = float(self.profile(t_ns * 1e-9))
        sample = (t_ns if wire_ns is None else wire_ns, value)
        port = self.port
        if not port:
            self._last = sample
            return [sample]
        if port.active('stale-stamp', t_ns) is not None:
            if self._stuck is None:
                self._stuck = self._last if self._last is not None else sample
            out = [self._stuck]
            self.counts['repeated_samples'] += 1
        else:
            self._stuck = None
            bad = port.active('bad-demand', t_ns)
            if bad is not None:
                sample = (sample[0], bad.value)
                self.counts['bad_samples'] += 1
            else:
                self._last = sample
            out = [sample]
            if port.dropped(t_ns):
                out = []
                self.counts['dropped_samples'] += 1
        extra = [(s, value) for s in port.extra_stamps(t_ns, self.period_ns)]
        self.counts['extra_samples'] += len(extra)
        return out + extra
