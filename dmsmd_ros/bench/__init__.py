"""Benchmarks of issue 5 (and the speed figures of issues 2 and 3).

One subcommand of ``python -m dmsmd_ros.bench`` (or ``scripts/bench``) per table/figure:

* ``accuracy`` — the paper's Fig. 2 extended (:mod:`.accuracy`, claims in :mod:`.claims`),
* ``fig1`` — the paper's Fig. 1, 8-agent ring trajectories and error over time (:mod:`.fig1`),
* ``communication`` — floats stored, CDR bytes sent per agent per step (:mod:`.communication`),
* ``scaling`` — core wall time per step vs n, memory, DMSMD at n = 1000, DSMD in a minute
  (:mod:`.scaling`, :mod:`.throughput`),
* ``ros`` — steps/s of the single-process ROS driver (:mod:`.ros_speed`),
* ``mapping`` — the paper's distributed-mapping example (:mod:`.mapping`, figures in :mod:`.mapping_plots`).

Every output file carries its provenance (:mod:`.provenance`); every speed figure is
also given as a ratio against a baseline measured in the same run (:mod:`.timing`).
Only :mod:`.communication` (wire encoding) and :mod:`.ros_speed` touch ROS, and they
import it lazily.
"""
