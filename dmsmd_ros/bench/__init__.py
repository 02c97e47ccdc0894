"""The benchmarks: every table and figure under ``benchmarks/``, with the command and revision that made it.

One subcommand of ``python -m dmsmd_ros.bench`` (or ``scripts/bench``) per table/figure:

* ``accuracy`` — the paper's Fig. 2 extended (:mod:`.accuracy`, claims in :mod:`.claims`),
* ``fig1`` — the paper's Fig. 1, 8-agent ring trajectories and error over time (:mod:`.fig1`),
* ``communication`` — floats stored, CDR bytes sent per agent per step (:mod:`.communication`),
* ``scaling`` — core wall time per step vs n, memory, DMSMD at n = 1000, DSMD in a minute
  (:mod:`.scaling`, :mod:`.throughput`),
* ``ros`` — steps/s of the single-process ROS driver against its floors (:mod:`.ros_speed`, the mapping
  case in :mod:`.ros_mapping`, the lean transport and the minimal node in :mod:`.lean_transport`),
* ``mapping`` — the paper's distributed-mapping example (:mod:`.mapping`, figures in :mod:`.mapping_plots`),
* ``realdata`` — real LiDAR: the Intel Research Lab log split among robots, held-out floors
  (:mod:`.realdata`, figures in :mod:`.realdata_plots`),
* ``landmarks`` — real camera sightings: the landmarks of MR.CLAM Dataset 6, robust likelihoods, simulated
  teams with outliers (:mod:`.landmarks`),
* ``nonlinear`` — ranges and bearings by GVI against the batch MAP (:mod:`.nonlinear`),
* ``robustness`` — hostile input: the plausibility bound on genuine traffic, what oversized messages cost
  (:mod:`.robustness`).

Every output file carries its provenance (:mod:`.provenance`); every speed figure is
also given as a ratio against a baseline measured in the same run (:mod:`.timing`).
The modules that touch ROS (:mod:`.communication` for the wire encoding, :mod:`.ros_speed`,
:mod:`.ros_mapping`, :mod:`.robustness`) import it lazily; :mod:`.lean_transport` is imported only where
it runs (:mod:`.ros_speed`, scripts/minimal_split).
"""
