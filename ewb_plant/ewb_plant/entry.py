"""Console-script entries (``ewb-plant``, ``ros2 run ewb_plant plant``): see ewb_runtime.entry."""

from ewb_runtime.entry import run


def plant() -> None:
    run('ewb_plant.plant_node', 'PlantNode')
