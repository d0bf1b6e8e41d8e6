"""EWB control: the paper's laws, pad-friction estimators and reference shaping.

No ROS imports here; the node lives in :mod:`ewb_controller.controller_node`.
"""
