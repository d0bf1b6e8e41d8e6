"""The EWB suite's interface contract: topic names, QoS profiles, message types, conversions.

Standard interfaces only (no custom .msg can be built here). Every node and tool imports its
names from :mod:`ewb_msgs_py.interface`.
"""
