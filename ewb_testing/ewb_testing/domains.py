"""DDS domain ids that no other test on this host uses at the same time (parallel-safe).

Each id is held by an exclusive lock on a file in a directory every process shares; a crashed
test's lock dies with its process. Ids 101-199: the suite's own sessions use 10-99.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from pathlib import Path
from typing import Iterator

__all__ = ['private_domain', 'DOMAINS', 'SESSION_DOMAINS']

DOMAINS = range(101, 200)
#: A whole test session's domain (each pytest-xdist worker is a session of its own).
SESSION_DOMAINS = range(10, 100)
_DIR = Path(tempfile.gettempdir()) / 'ewb_testing_domains'


@contextlib.contextmanager
def private_domain(ids: range = DOMAINS) -> Iterator[int]:
    """A free domain id of ``ids``, held until the block ends (RuntimeError if all are
    taken)."""
    _DIR.mkdir(exist_ok=True)
    start = os.getpid() % len(ids)
    for i in range(len(ids)):
        domain = ids[(start + i) % len(ids)]
        fh = open(_DIR / f'{domain}.lock', 'w')
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        try:
            yield domain
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()
        return
    raise RuntimeError(f'every DDS domain id in {ids.start}-{ids.stop - 1} is in use')
