"""The node machinery shared by the localization agents, the mapping robots and the landmark robots:
waiting for neighbours in synchronous rounds (:mod:`.neighbour_waits`, :mod:`.lateness`), the first
messages once the neighbours listen (:mod:`.first_messages`), sending an outbox (:mod:`.outbox`),
joining neighbours that went on (:mod:`.catch_up`), the status topic (:mod:`.status`), has a
neighbour's own subscription matched (:mod:`.graph`), the run modes and the sync watchdog's period
(:mod:`.modes`), one ROS timer for the periodic work of many nodes (:mod:`.ticker`) and the loop of a
single-process driver (:mod:`.driver_loop`).  May import :mod:`dmsmd_ros.core`, :mod:`..interfaces`,
:mod:`..conventions` and :mod:`..recording` (the tap a driver hands its nodes).
"""
