"""Console-script entry of every EWB node: stop signals first, then the (slow) imports.

A launcher may stop a node while it is still importing numpy and rclpy; with the handler
installed first that stop ends the process in order (no KeyboardInterrupt traceback).
"""

from __future__ import annotations

import importlib
import os
import sys

from ewb_runtime.signals import install_stop_signals

__all__ = ['run']


def run(module: str, node_class: str) -> None:
    """Import ``module`` and run its ``node_class`` as this process' node.

    ``--version`` (before any ``--ros-args``) prints the package's version and exits.
    """
    args = sys.argv[1:]
    if '--version' in (args[:args.index('--ros-args')] if '--ros-args' in args else args):
        from ewb_runtime.signals import version_of
        print(version_of(module.split('.')[0]) % {'prog': os.path.basename(sys.argv[0])})
        return
    install_stop_signals()
    mod = importlib.import_module(module)
    from ewb_runtime.process import run_node_process
    run_node_process(getattr(mod, node_class))
