"""What travels between the nodes: topic names (:mod:`.topics`), QoS profiles (:mod:`.qos`), the message
layouts with their checks (:mod:`.wire` for the localization network, :mod:`.map_wire` for the mapping
robots) and the CDR codecs underneath (:mod:`.cdr` writes and reads ``Float64MultiArray``, :mod:`.cdr_read`
reads the standard types of a recording).  The message classes come from :mod:`.msg_types`, None without
ROS: the report reads recorded bytes through the same checks without rclpy.  May import
:mod:`dmsmd_ros.core` and :mod:`dmsmd_ros.mapping`, nothing else of :mod:`dmsmd_ros.ros`.
"""
