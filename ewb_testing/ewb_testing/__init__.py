"""Integration tests on the EWB topics, for the suite's own tests and for yours.

Installed with the suite, it is a pytest plugin (entry point ``pytest11``): its fixtures are
there in any test file, nothing to import. The pieces, also usable without pytest:

* :func:`bringup` runs a scenario through the nodes (``ewb-bringup``: separate processes, real
  DDS) on a private domain, :func:`offline` runs it without ROS (``ewb-sim run``); both return a
  :class:`Run` (trace, metrics, fault figures). :func:`assert_same_run` holds a lockstep run to
  the offline one, step for step.
* :class:`Probe` subscribes to any EWB topic, records and publishes, and waits by the
  middleware's match events rather than by sleeps; :class:`NodeProcess` is one node as a
  process.
* :class:`LossyLink` puts a node behind a lossy or partitioned network link (a network
  namespace, a veth pair, nftables drop rules: needs root).
* :func:`private_domain` hands out a DDS domain id no other test on this host uses.
"""

from ewb_testing.domains import private_domain
from ewb_testing.runs import (Run, assert_same_figures, assert_same_run, bringup, offline,
                              TRACE_COLUMNS_COMPARED)
from ewb_testing.probe import NodeProcess, Probe, processes_on_domain, status_values
from ewb_testing.netns import LossyLink

__all__ = ['Run', 'bringup', 'offline', 'assert_same_run', 'assert_same_figures',
           'TRACE_COLUMNS_COMPARED', 'Probe', 'NodeProcess', 'status_values',
           'processes_on_domain', 'LossyLink',
           'private_domain']
