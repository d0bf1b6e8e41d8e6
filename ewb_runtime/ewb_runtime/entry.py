"""Console-script entry of every EWB node: stop signals first, then the (slow) imports.

A launcher may stop a node while it is still importing numpy and rclpy; with the handler
installed first that stop ends the process in order (no KeyboardInterrupt traceback).
"""

from __future__ import annotations

import importlib
import os
import sys

from ewb_runtime.signals import install_stop_signals

__all__ = ['run', 'single_threaded_blas']

#: The variable OpenBLAS (numpy's BLAS in these wheels) reads when it is loaded.
BLAS_THREADS_ENV = 'OPENBLAS_NUM_THREADS'


def single_threaded_blas() -> None:
    """No BLAS thread pool in this process (unless the user's environment asks for one).

    Must run before numpy is imported: OpenBLAS starts its pool when it is loaded. The nodes'
    numpy work is the 5th-order model and the law, far below any size OpenBLAS would spread over
    threads, so the pool only costs: its threads spin as they start (measured here: 0.43-0.57
    CPU-s and 0.16-0.26 s of wall time more for a one-corner ewb-bringup, whose five processes
    start at once on two cores), and a realtime node puts every thread of the process under
    SCHED_FIFO, the pool's too.
    Children inherit the setting (ewb-bringup's nodes).
    """
    os.environ.setdefault(BLAS_THREADS_ENV, '1')


def run(module: str, node_class: str) -> None:
    """Import ``module`` and run its ``node_class`` as this process' node.

    Before any ``--ros-args``: ``--version`` prints the package's version, ``--help`` the
    node's parameters, without starting the node; anything else there is refused (exit 2).
    """
    args = sys.argv[1:]
    own = args[:args.index('--ros-args')] if '--ros-args' in args else args
    prog = os.path.basename(sys.argv[0])
    if '--version' in own:
        from ewb_runtime.signals import version_of
        print(version_of(module.split('.')[0]) % {'prog': prog})
        return
    single_threaded_blas()
    if '--help' in own or '-h' in own:
        # Without starting anything: the node class knows its parameters.
        # Without starting anything: the node module knows its parameters.
        from ewb_runtime.parameters import help_text
        mod = importlib.import_module(module)
        specs = getattr(mod, f'{module.rsplit(".", 1)[1].removesuffix("_node")}_specs')
        about = ' '.join((mod.__doc__ or prog).strip().split('\n\n')[0].split())
        print(f'usage: {prog} [--version] [--help] [--ros-args -p NAME:=VALUE ...]\n\n'
              f'{about}\n\n'
              f'parameters (-p NAME:=VALUE, or a params_file / --params-file):\n'
              f'{help_text(specs())}')
        return
    if own:
        print(f'{prog}: unknown argument {own[0]!r} (node options go after --ros-args; '
              f'--help lists them)', file=sys.stderr)
        raise SystemExit(2)
    install_stop_signals()
    mod = importlib.import_module(module)
    from ewb_runtime.process import run_node_process
    run_node_process(getattr(mod, node_class))
