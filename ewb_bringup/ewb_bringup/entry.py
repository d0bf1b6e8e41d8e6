"""Console-script entry of the clock authority (``ewb-clock``): see ewb_runtime.entry."""

from ewb_runtime.entry import run


def clock() -> None:
    run('ewb_bringup.clock_node', 'ClockNode')
