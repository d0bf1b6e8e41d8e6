"""Input guards every node applies before a sample may act (plain Python, no rclpy).

* :class:`SourceGate` - one writer per command topic. A sample names its writer in its source
  tag (``header.frame_id``, see :mod:`ewb_msgs_py.interface`); the gate binds to the expected
  writer (or the first one, if none is configured) and refuses every other. Within the bound
  writer the DDS publication sequence must increase: a second process claiming the same name
  interleaves its own sequence and is refused as well.
* :class:`StampGate` - a sample whose stamp repeats, goes backwards, jumps implausibly far, is
  off the period grid (lockstep) or lies outside a window around the reader's clock (realtime)
  is refused. The law's period never comes from a stamp.
"""

from __future__ import annotations

import collections
import math

__all__ = ['SourceGate', 'StampGate', 'in_range']

#: Foreign writers remembered by name (the most frequent are kept).
MAX_FOREIGN = 64


class SourceGate:
    """Admit samples of one writer, named by its source tag.

    Parameters
    ----------
    expected : str
        Fully qualified node name of the writer to bind to; empty binds the first writer seen.
    what : str
        Name of the input, for the refusal messages.
    """

    def __init__(self, expected: str, what: str) -> None:
        self.expected = expected
        self.what = what
        self.bound: str | None = expected or None
        self._last_seq: int | None = None
        self.foreign: collections.Counter[str] = collections.Counter()
        self.duplicates = 0

    def admit(self, source: str, sequence: int | None = None) -> str | None:
        """None if the sample may act, else the reason it is refused."""
        if self.bound is None:
            self.bound = source
        if source != self.bound:
            if source not in self.foreign and len(self.foreign) >= MAX_FOREIGN:
                # Bounded memory whatever a rogue writer names itself.
                keep = self.foreign.most_common(MAX_FOREIGN // 2)
                self.foreign = collections.Counter(dict(keep))
            self.foreign[source] += 1
            return (f'{self.what} from {source or "an untagged writer"!r} refused: bound to '
                    f'{self.bound!r} (one writer per command topic)')
        if sequence is not None:
            if self._last_seq is not None and sequence <= self._last_seq:
                self.duplicates += 1
                return (f'{self.what} from {source!r} refused: publication sequence '
                        f'{sequence} after {self._last_seq} (a second writer with the same '
                        'name)')
            self._last_seq = sequence
        return None

    def restart(self) -> None:
        """The bound writer went silent: accept its sequence from the start again (a restart)."""
        self._last_seq = None
        if not self.expected:
            self.bound = None


def in_range(value: float, low: float, high: float) -> bool:
    return math.isfinite(value) and low <= value <= high


class StampGate:
    """Plausibility of sample stamps against the previous valid one and the reader's clock.

    Parameters
    ----------
    what : str
        Name of the input, for the messages.
    period_ns : int
        The configured period of the stream (its rate); 0 for an aperiodic stream.
    max_gap_ns : int
        Largest step from the previous valid stamp that is still plausible.
    on_grid : bool
        Stamps must be whole multiples of the period (lockstep, simulated time).
    max_age_ns, max_lead_ns : int or None
        With the reader's clock ``now_ns``: a stamp older than ``max_age_ns`` or ahead of it by
        more than ``max_lead_ns`` is refused (realtime); None skips the check.
    strictly_increasing : bool
        False lets a stamp repeat (a demand stream may resend the same time).
    """

    def __init__(self, what: str, period_ns: int, max_gap_ns: int, *, on_grid: bool = False,
                 max_age_ns: int | None = None, max_lead_ns: int | None = None,
                 strictly_increasing: bool = True) -> None:
        self.what = what
        self.period_ns = int(period_ns)
        self.max_gap_ns = int(max_gap_ns)
        self.on_grid = on_grid
        self.max_age_ns = max_age_ns
        self.max_lead_ns = max_lead_ns
        self.strict = strictly_increasing
        self.last_ns: int | None = None
        #: After a restart: the stamp may go back (a restarted writer), never repeat.
        self._restarted_ns: int | None = None

    def check(self, stamp_ns: int, now_ns: int | None = None) -> str | None:
        """None if the stamp is plausible (and it becomes the previous one), else the reason."""
        why = self._why(stamp_ns, now_ns)
        if why is None:
            self.last_ns = stamp_ns
            self._restarted_ns = None
            return None
        return f'{self.what} stamped {stamp_ns * 1e-9:.9f} s refused: {why}'

    def _why(self, stamp_ns: int, now_ns: int | None) -> str | None:
        if stamp_ns < 0:
            return 'negative stamp'
        if self.on_grid and self.period_ns and stamp_ns % self.period_ns:
            return f'not on the {self.period_ns * 1e-9:g} s period grid'
        if now_ns is not None:
            if self.max_age_ns is not None and now_ns - stamp_ns > self.max_age_ns:
                return (f'{(now_ns - stamp_ns) * 1e-9:.6f} s old (more than '
                        f'{self.max_age_ns * 1e-9:g} s)')
            if self.max_lead_ns is not None and stamp_ns - now_ns > self.max_lead_ns:
                return (f'{(stamp_ns - now_ns) * 1e-9:.6f} s in the future (more than '
                        f'{self.max_lead_ns * 1e-9:g} s)')
        last = self.last_ns
        if last is None and self._restarted_ns is not None and stamp_ns == self._restarted_ns \
                and self.strict:
            return 'repeats the stamp before the silence (a stuck writer, not a restart)'
        if last is not None:
            if stamp_ns == last and self.strict:
                return 'repeats the previous stamp'
            if stamp_ns < last:
                return f'goes backwards from {last * 1e-9:.9f} s'
            if stamp_ns - last > self.max_gap_ns:
                return (f'jumps {(stamp_ns - last) * 1e-9:.6f} s ahead of the previous one '
                        f'(more than {self.max_gap_ns * 1e-9:g} s)')
        return None

    def restart(self) -> None:
        """Forget the previous stamp (after a silence: the writer may have restarted and
        begin a new sequence), but go on refusing that very stamp again: a writer stuck on
        its last sample is no restart."""
        if self.last_ns is not None:
            self._restarted_ns = self.last_ns
        self.last_ns = None
