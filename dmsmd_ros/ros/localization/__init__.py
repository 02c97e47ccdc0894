"""The localization network: the ``agent`` node (:mod:`.agent_node`; its parameters, checks and ``--help``
in :mod:`.configuration`, what it accepts from each neighbour in :mod:`.expectations`, its receive-side
fault injection in :mod:`.faults`), the ``world`` node (:mod:`.world_node`) and the single-process driver
that runs them all (:mod:`.driver`).  May import :mod:`dmsmd_ros.core` and every subpackage of
:mod:`dmsmd_ros.ros` but :mod:`..mapping`.
"""
