"""Readers of recorded robot data, ROS-free: one module per file format.

Each reader checks a whole file before it returns anything — every line it uses is parsed and
validated against :mod:`dmsmd_ros.core.limits`, and the first bad one stops it with a
:class:`~.errors.DataFileError` naming the file and the line — so nothing half-read reaches an
estimate.  :mod:`.textfile` opens gzip or plain text within the limits, :mod:`.errors` holds the
error and the command-line convention (one line, exit code 2), :mod:`.carmen` reads Carmen LiDAR
logs, :mod:`.mrclam` the landmark sightings of the UTIAS MR.CLAM dataset.  The readers may use
:mod:`dmsmd_ros.core` and :mod:`dmsmd_ros.mapping`; nothing here imports ROS.
"""
