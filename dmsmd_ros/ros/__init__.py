"""The ROS 2 layer: thin rclpy adapters around :mod:`dmsmd_ros.core` and :mod:`dmsmd_ros.mapping` (no estimator math).

One subpackage per concern, each importing only the layers below it (the import-walk test,
``test/test_imports.py``, checks the order; ``docs/architecture.md`` draws it):

* :mod:`.interfaces` — what travels between nodes: topic names, QoS, message layouts and their CDR codecs;
* :mod:`.conventions` — what every executable does: parameters and ``--help``, ROS arguments, stopping
  on a signal, spinning one node, finding a scenario file;
* :mod:`.recording` — the recorder and the MCAP files it writes, the schemas and markers in them, and the
  tap through which the single-process drivers record their own nodes;
* :mod:`.network` — the node machinery shared by the agents and the mapping robots: waiting for
  neighbours, the ROS graph checks, the run modes, one timer for many nodes, the single-process driver loop;
* :mod:`.localization` — the ``agent`` and ``world`` nodes and their single-process driver;
* :mod:`.mapping` — the ``mapper`` and ``mapping_world`` nodes and their single-process driver.

Beside them, :mod:`.executables` holds the console entry points of every executable and :mod:`.simulate`
the ``simulate`` command line, which runs either driver.
"""
