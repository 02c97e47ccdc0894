"""The conventions every executable follows: parameter descriptors, declaring a table and ``--help``
(:mod:`.params`), what the ROS arguments give a node before it exists (:mod:`.rosargs`), a network
node's name from its id (:mod:`.node_names`), rejected input counted and logged once
(:mod:`.rejections`), SIGINT and SIGTERM as a polled flag (:mod:`.stop`, imported before anything
heavy), spinning one node to a clean exit (:mod:`.runner`, with the native exit of :mod:`.exit_timer`
for a hung teardown) and finding a scenario file by path or installed name (:mod:`.scenario_files`).
May import :mod:`dmsmd_ros.core`, nothing else of :mod:`dmsmd_ros.ros`.
"""
