"""A car braked by four EWB corners, offline: chassis, wheels, tyres, sensors, ABS, metrics.

No ROS imports here (the package is plain numpy/scipy); ``ewb-sim vehicle`` runs it.
"""
