"""Console-script entries (``ewb-vehicle``, ``ewb-abs``; ``ros2 run ewb_vehicle vehicle|abs``):
see ewb_runtime.entry."""

from ewb_runtime.entry import run


def vehicle() -> None:
    run('ewb_vehicle.vehicle_node', 'VehicleNode')


def abs_law() -> None:
    run('ewb_vehicle.abs_node', 'AbsNode')
