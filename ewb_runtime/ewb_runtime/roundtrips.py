"""Sample-published to answer-received times, in a fixed histogram (plain Python and numpy).

Bounded memory and small on purpose: a status built from the 1 kHz loop's thread when an ERROR
is new reads the percentiles, and a cumulative sum over 200k bins cost a millisecond there.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ['RoundTrips']


class RoundTrips:
    BIN_US = 5.0
    BINS = 20_000                     # up to 100 ms; anything later lands in the last bin

    def __init__(self) -> None:
        self.hist = np.zeros(self.BINS, dtype=np.int64)
        self.n = 0
        self.max_s = 0.0

    def add(self, seconds: float) -> None:
        self.hist[min(self.BINS - 1, max(0, int(seconds * 1e6 / self.BIN_US)))] += 1
        self.n += 1
        self.max_s = max(self.max_s, seconds)

    def percentiles_us(self, *qs: float) -> list[float]:
        if not self.n:
            return [math.nan for _ in qs]
        cum = np.cumsum(self.hist)
        return [(int(np.searchsorted(cum, q / 100.0 * self.n)) + 0.5) * self.BIN_US for q in qs]

    def percentile_us(self, q: float) -> float:
        return self.percentiles_us(q)[0]

    def values(self) -> dict[str, Any]:
        """``rtt_p50_us``, ``rtt_p99_us``, ``rtt_max_us`` once there is one."""
        if not self.n:
            return {}
        p50, p99 = self.percentiles_us(50, 99)
        return {'rtt_p50_us': p50, 'rtt_p99_us': p99, 'rtt_max_us': round(self.max_s * 1e6, 1)}
