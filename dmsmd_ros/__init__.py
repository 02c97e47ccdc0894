"""dmsmd_ros: distributed Bayesian estimation on marginal densities (ROS 2 Jazzy)."""

__version__ = "0.1.0"
