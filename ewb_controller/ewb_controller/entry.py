"""Console-script entries (``ewb-controller``, ``ewb-demand``): see ewb_runtime.entry."""

from ewb_runtime.entry import run


def controller() -> None:
    run('ewb_controller.controller_node', 'ControllerNode')


def demand() -> None:
    run('ewb_controller.demand_node', 'DemandNode')
