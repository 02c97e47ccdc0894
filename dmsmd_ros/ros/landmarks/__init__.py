"""The landmark robots with ROS: one node per robot of an MR.CLAM dataset (docs/mrclam.md, "With ROS").

* :mod:`.agent_node` — the ``landmark_agent`` executable: a robot that estimates the landmarks it holds
  by the marginal algorithm's step functions, from the player's sightings and its neighbours' marginals;
* :mod:`.markers` — its estimate as a ``visualization_msgs/MarkerArray`` (points, 2-sigma ellipses);
* :mod:`.driver` — the player and every robot's node in one process (``python -m dmsmd_ros.ros.landmarks``).
"""
