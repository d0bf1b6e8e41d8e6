"""EWB plant: parameters, the paper's full and reduced models, and an exact simulator.

No ROS imports here; the node lives in :mod:`ewb_plant.plant_node`.
"""

from ewb_plant.params import EWBParams, ParameterError, load_params, nominal_params

__all__ = ['EWBParams', 'ParameterError', 'load_params', 'nominal_params']
