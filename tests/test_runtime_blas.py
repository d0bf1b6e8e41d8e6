"""Node processes run without a BLAS thread pool (ewb_runtime.entry.single_threaded_blas).

OpenBLAS starts its pool when numpy loads it; in a realtime node every thread of the process is
put under SCHED_FIFO, and the pool's threads spin as they start. Counted here by the threads
the kernel lists for the process after ``import numpy``.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

CHILD = """
import os, sys
if sys.argv[1] == 'entry':
    from ewb_runtime.entry import single_threaded_blas
    single_threaded_blas()
import numpy
numpy.ones((64, 64)) @ numpy.ones((64, 64))
print(len(os.listdir('/proc/self/task')))
"""


def _threads(how: str, blas_env: str | None) -> int:
    env = {k: v for k, v in os.environ.items() if k != 'OPENBLAS_NUM_THREADS'}
    if blas_env is not None:
        env['OPENBLAS_NUM_THREADS'] = blas_env
    out = subprocess.run([sys.executable, '-c', CHILD, how], env=env, capture_output=True,
                         text=True, timeout=60, check=True).stdout
    return int(out.strip())


def test_an_entry_point_loads_numpy_without_a_blas_pool():
    assert _threads('entry', None) == 1


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason='OpenBLAS makes no pool on 1 CPU')
def test_without_it_numpy_starts_a_pool_and_the_users_setting_wins():
    # The control: the count above is the setting's doing, not numpy's default here.
    assert _threads('plain', None) > 1
    assert _threads('entry', '2') == 2
