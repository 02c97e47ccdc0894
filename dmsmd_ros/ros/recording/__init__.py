"""Recording a run: the ``recorder`` node (:mod:`.recorder`), where its file goes (:mod:`.output`), the
single-process drivers' recording (:mod:`.driver_recording`, through the publishers' tap of :mod:`.tap`),
the MCAP writer in a thread or a child process (:mod:`.mcap_file`, :mod:`.mcap_process`), the ros2msg
schemas and type hashes (:mod:`.schemas`), the Foxglove markers (:mod:`.markers`) and the rosbag2
metadata (:mod:`.bag_metadata`).  :mod:`.schemas` and :mod:`.markers` need no ROS (the report reads them).
May import :mod:`dmsmd_ros.core`, :mod:`dmsmd_ros.mapping`, :mod:`..interfaces` and :mod:`..conventions`.
"""
