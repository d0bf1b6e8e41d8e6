"""Stale Fast DDS shared-memory ports of a domain, removed before this process opens its own.

Why: a shared-memory port (``/dev/shm/fastrtps_port<N>``, N the RTPS port number) is reference
counted by the processes that use it and removed by the last one that closes it. A process that
is killed never closes it, and the next participant with that port number opens the old file as
it is - at the depth it was made with. A port left by a stock participant (512 samples) would
so undo the suite's deeper port (``fastdds_localhost_profile.xml``, 8192) for as long as the
file stays; on this machine 212 of 280 port files had no owner alive.

A port is removed only when no process alive uses it: its named mutex held (Fast DDS opens and
creates ports under it, so nobody opens it meanwhile), no reader's lock on it (the ``_el`` and
``_sl`` files Fast DDS locks while a reader listens), and no process mapping it
(``/proc/*/maps``). Only this domain's port numbers are looked at (7400 + 250 x domain, 250
ports). Everything here is best effort: a port that cannot be examined is left as it is.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import os
import re
import time
from pathlib import Path
from typing import Iterator

__all__ = ['SHM_DIR', 'domain_ports', 'mapped_ports', 'remove_stale_ports']

SHM_DIR = Path('/dev/shm')
_PREFIX = 'fastrtps_port'
#: How long to wait for a port's mutex before leaving the port alone, s.
MUTEX_WAIT_S = 0.1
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
            text = (proc / 'maps').read_text()
        except OSError:
            continue
        found.update(int(m) for m in _MAPPED.findall(text))
    return found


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
    if not sem:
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


def _reader_listens(port: int) -> bool:
    """Whether a process holds the reader's lock of the port (call with its mutex held)."""
    for suffix in ('_el', '_sl'):
        try:
            fd = os.open(SHM_DIR / f'{_PREFIX}{port}{suffix}', os.O_RDONLY)
        except FileNotFoundError:
            continue
        except OSError:
            return True                   # cannot tell: treat as in use
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(fd, fcntl.LOCK_UN)
        except OSError:
            return True
        finally:
            os.close(fd)
    return False


def remove_stale_ports(domain_id: int) -> list[int]:
    """Remove the port files of ``domain_id`` that no process alive uses (module docstring);
    returns the port numbers removed."""
    if not 0 <= domain_id <= 232 or not SHM_DIR.is_dir():
        return []
    present = [p for p in domain_ports(domain_id) if (SHM_DIR / f'{_PREFIX}{p}').exists()]
    if not present:
        return []
    in_use = mapped_ports()
    candidates = [p for p in present if p not in in_use]
    libc = _libc() if candidates else None
    if libc is None:
        return []
    removed: list[int] = []
    with contextlib.ExitStack() as stack:
        held = [p for p in candidates if stack.enter_context(_port_mutex(libc, p))]
        if not held:
            return []
        in_use = mapped_ports()           # again: a port opened before we held its mutex
        for port in held:
            if port in in_use or _reader_listens(port):
                continue
            try:
                (SHM_DIR / f'{_PREFIX}{port}').unlink()
            except OSError:
                continue
            removed.append(port)
    return removed
