"""DDS domain ids that no other test on this host uses at the same time (parallel-safe).

Each id is held by an exclusive lock on a file in a directory every process shares; a crashed
test's lock dies with its process. Ids 101-199: the suite's own sessions use 10-99.

The ids are handed out in turn (a counter every process shares), not from the caller's pid:
one process's tests each get another id than the test before. A test that SIGKILLs a node
leaves that node's Fast DDS shared-memory ports behind, at port numbers of its domain, and a
participant of the next test with the same participant index then reopens a port someone else
may still map. That is the likely cause of the one run in which a plant never matched an
external controller started on the id the test before had used (1 of 2 readers for 290 s).
Ids in turn keep a domain idle for the ~100 tests in between.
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


def _next_start(ids: range) -> int:
    """The index in ``ids`` to try first: one past the last one handed out from ``ids``."""
    with open(_DIR / f'next-{ids.start}-{ids.stop}', 'a+') as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        fh.seek(0)
        text = fh.read().strip()
        start = int(text) if text.isdigit() else os.getpid()
        fh.seek(0)
        fh.truncate()
        fh.write(str((start + 1) % len(ids)))
    return start % len(ids)


@contextlib.contextmanager
def private_domain(ids: range = DOMAINS) -> Iterator[int]:
    """A free domain id of ``ids``, held until the block ends (RuntimeError if all are
    taken)."""
    _DIR.mkdir(exist_ok=True)
    start = _next_start(ids)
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
