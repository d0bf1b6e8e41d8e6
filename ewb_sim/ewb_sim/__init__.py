"""Offline scenario runner (``ewb-sim``): plant and control law in one process, no ROS."""
