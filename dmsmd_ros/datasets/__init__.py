"""Readers of public robotics datasets (ROS-free): they turn a dataset's files into the inputs of
the core estimators, validating every line (a bad line stops the read with its file and line)."""
