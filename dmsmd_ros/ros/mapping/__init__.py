"""The mapping robots: the ``mapper`` node (:mod:`.mapper_node`), the ``mapping_world`` node that drives
the robots and publishes their scans and poses (:mod:`.mapping_world_node`), and the single-process driver
that runs them all (:mod:`.driver`).  May import :mod:`dmsmd_ros.core`, :mod:`dmsmd_ros.mapping` and every
subpackage of :mod:`dmsmd_ros.ros` but :mod:`..localization`.
"""
