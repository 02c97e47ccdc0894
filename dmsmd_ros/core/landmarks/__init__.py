"""Landmark problems: robots with known poses that estimate static landmarks together (DESIGN.md §10).

* :mod:`.observations` — the stream of sightings (agent, landmark, time, sensor pose, measurement)
  and its time windows (the steps);
* :mod:`.problem` — agents, their communication graph, the landmarks each holds, the prior and the
  options: the contexts of the marginal algorithm's step functions;
* :mod:`.run` — the batch simulator: every robot's marginal DMSMD, or centralized GVI;
* :mod:`.map_estimate` — the batch MAP of the same likelihood by an independent optimizer;
* :mod:`.synthetic` — simulated robots, landmarks and sightings, with injected outliers.

The measurement model is a known-pose likelihood (:mod:`dmsmd_ros.core.likelihoods.pose_range_bearing`),
updated by the same GVI step and cubature as the localization models (:mod:`dmsmd_ros.core.gvi`),
with any loss of :mod:`dmsmd_ros.core.robust`.  A dataset reader gives the observations
(:mod:`dmsmd_ros.datasets.mrclam`).
"""
