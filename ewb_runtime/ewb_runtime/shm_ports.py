"""Stale Fast DDS shared-memory ports of a domain, removed before this process opens its own.

Why: a shared-memory port (``/dev/shm/fastrtps_port<N>``, N the RTPS port number) is reference
counted by the processes that use it and removed by the last one that closes it. A process that
is killed never closes it, and the next participant with that port number opens the old file as
it is - at the depth it was made with. A port left by a stock participant (512 samples) would
so undo the suite's deeper port (``fastdds_localhost_profile.xml``, 8192) for as long as the
file stays (on this machine 212 of 280 port files had no lock file, see below).

Fast DDS resets a port itself when its reader died: the reader's lock file (``_el``, ``_sl``)
is then there and unlocked. What it reopens as it is, is a port with no lock file at all: one
that only writers opened (a writer opens its reader's port, creating it if need be) and whose
users are all dead. Those are removed here, one at a time, each only while its named mutex is
held (Fast DDS opens and creates ports under it, so nobody opens it meanwhile), no lock file
has appeared and no process maps it (``/proc/*/maps``). Only this domain's port numbers are
looked at (7400 + 250 x domain, 250 ports), and for at most :data:`BUDGET_S` in all: Fast DDS
waits 2 s for a port's mutex before it takes the port anyway. Everything here is best effort:
a port that cannot be examined is left as it is. Not seen from here: a writer in another PID
namespace (a container sharing this /dev/shm) - its port would count as unused.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import time
from pathlib import Path
from typing import Iterator

__all__ = ['SHM_DIR', 'domain_ports', 'mapped_ports', 'remove_stale_ports']

SHM_DIR = Path('/dev/shm')
_PREFIX = 'fastrtps_port'
#: How long to wait for a port's mutex before leaving the port alone, s.
MUTEX_WAIT_S = 0.02
#: How long all the removals may take, s (well inside Fast DDS' 2 s wait for a port's mutex).
BUDGET_S = 0.5
_MAPPED = re.compile(r'/dev/shm/' + _PREFIX + r'(\d+)$', re.MULTILINE)


def domain_ports(domain_id: int) -> range:
    """The RTPS port numbers of ``domain_id`` (RTPS 9.6.1.1: PB 7400, DG 250)."""
    base = 7400 + 250 * domain_id
    return range(base, base + 250)


def mapped_ports() -> set[int]:
    """Port numbers of every shared-memory port some process (that this one may inspect) maps."""
    found: set[int] = set()
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            text = (proc / 'maps').read_text(errors='replace')
        except OSError:
            continue
        found.update(int(m) for m in _MAPPED.findall(text))
    return found


_SEM_FAILED = ctypes.c_void_p(-1).value


class _timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


def _libc() -> ctypes.CDLL | None:
    try:
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
    except OSError:
        return None
    libc.sem_open.restype = ctypes.c_void_p
    libc.sem_open.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_uint, ctypes.c_uint]
    libc.sem_timedwait.argtypes = [ctypes.c_void_p, ctypes.POINTER(_timespec)]
    libc.sem_post.argtypes = [ctypes.c_void_p]
    libc.sem_close.argtypes = [ctypes.c_void_p]
    return libc


@contextlib.contextmanager
def _port_mutex(libc: ctypes.CDLL, port: int) -> Iterator[bool]:
    """Hold the port's named mutex (boost's named_mutex: a POSIX semaphore, as Fast DDS opens
    it: created with the value 1 if missing). Yields whether it was taken in time."""
    sem = libc.sem_open(f'/{_PREFIX}{port}_mutex'.encode(), os.O_CREAT, 0o644, 1)
    if not sem or sem == _SEM_FAILED:       # SEM_FAILED is (sem_t *) -1, not NULL
        yield False
        return
    deadline = time.time() + MUTEX_WAIT_S
    when = _timespec(int(deadline), int((deadline % 1.0) * 1e9))
    held = libc.sem_timedwait(sem, ctypes.byref(when)) == 0
    try:
        yield held
    finally:
        if held:
            libc.sem_post(sem)
        libc.sem_close(sem)


def _has_lock_file(port: int) -> bool:
    return any((SHM_DIR / f'{_PREFIX}{port}{suffix}').exists() for suffix in ('_el', '_sl'))


def remove_stale_ports(domain_id: int) -> list[int]:
    """Remove the port files of ``domain_id`` that Fast DDS would reopen as they are and that no
    process alive uses (module docstring); returns the port numbers removed."""
    if not 0 <= domain_id <= 232 or not SHM_DIR.is_dir():
        return []
    present = [p for p in domain_ports(domain_id)
               if (SHM_DIR / f'{_PREFIX}{p}').exists() and not _has_lock_file(p)]
    if not present:
        return []
    in_use = mapped_ports()
    candidates = [p for p in present if p not in in_use]
    libc = _libc() if candidates else None
    if libc is None:
        return []
    removed: list[int] = []
    deadline = time.monotonic() + BUDGET_S
    for port in candidates:
        if time.monotonic() > deadline:
            break
        with _port_mutex(libc, port) as held:
            # Again, under the mutex: opened meanwhile by a reader or a writer?
            if not held or _has_lock_file(port) or port in mapped_ports():
                continue
            try:
                (SHM_DIR / f'{_PREFIX}{port}').unlink()
            except OSError:
                continue
            removed.append(port)
    return removed
