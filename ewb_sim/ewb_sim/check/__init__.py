"""``ewb-check``: one command that scores a brake law against a fixed battery - the paper's
scenarios, tracking against the 12 V time-optimal bound, an ABS pattern and the frequency
response, a robustness sweep, controller-side faults - and says in words what failed, where,
and the command that reruns it (docs/conformance.md).

* :mod:`ewb_sim.check.law` - the law under test and the commands that rerun its cases;
* :mod:`ewb_sim.check.battery` - the groups and their limits; :mod:`ewb_sim.check.faults` - the
  fault cases;
* :mod:`ewb_sim.check.report` - report.md, report.html, report.json and the figures;
* :mod:`ewb_sim.check.external` - a controller node the user runs, through ``ewb-bringup``.
"""

from ewb_sim.check.cli import main

__all__ = ['main']
