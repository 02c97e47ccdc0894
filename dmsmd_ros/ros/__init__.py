"""The ROS 2 layer: thin rclpy adapters around :mod:`dmsmd_ros.core` (no estimator math here)."""
