"""Reports from MCAP recordings: ``report RUN.mcap [--out DIR]`` writes PNG plots and a summary.

Reads only the recording (never a running system or internal state):
:mod:`.recording` scans the file, :mod:`.analysis` builds the series (including the
centralized posterior recomputed from the recorded measurements), :mod:`.plots` draws them
and :mod:`.summary` writes ``summary.md`` and ``summary.json``.  No ROS needed.
"""
