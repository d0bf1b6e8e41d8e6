"""Recorder and bag tools of the EWB suite: rosbag2-layout MCAP bags."""
