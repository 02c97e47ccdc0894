"""The ``player`` executable: a recorded data set published as each robot's sensor messages.

:mod:`.player_node` plays a source (:mod:`dmsmd_ros.datasets.playback`: the interface, ROS-free) at
the data set's own timing scaled by ``rate``, or in sync mode as fast as the consumers take it;
:mod:`.publishers` maps each kind of item of a frame to its message type, topic and encoder.  May
import :mod:`dmsmd_ros.core`, :mod:`dmsmd_ros.mapping`, :mod:`dmsmd_ros.datasets`, :mod:`..interfaces`,
:mod:`..conventions`, :mod:`..recording` (the tap of a driver) and :mod:`..network`; the mapping and
localization drivers import it.
"""
