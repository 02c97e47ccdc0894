"""The paper's distributed-mapping example, ROS-free (paper Sec. VII, "Distributed Mapping: An Example").

Seven robots learn a kernel logistic-regression occupancy map from 2-D LiDAR; each
holds the weights of the RBF features near its own trajectory and reaches consensus
on the weights it shares by exchanging diagonal-Gaussian marginals (Lemma ``dgvis``).

* :mod:`.floorplan` — a seeded synthetic office floor (rooms, corridors, doors as wall segments),
* :mod:`.trajectories` — one trajectory per robot over its own part of the floor,
* :mod:`.lidar` — the 2-D LiDAR simulator and the scan -> labelled points conversion,
* :mod:`.features` — RBF feature points, featurization, per-robot feature subsets, held kernel mass,
* :mod:`.scenario` — the YAML mapping scenario (schema, validation) and the builder of all data,
* :mod:`.data` — training streams, verification sets and data-gap discs per robot,
* :mod:`.algorithms` — the step functions (centralized, full-state, marginal, isolated,
  full-covariance marginal and centralized),
* :mod:`.engine` — the vectorized engine across robots and the batch simulator,
* :mod:`.metrics` — L1, NLL, accuracy, AUC; occupancy grids with unknown cells,
* :mod:`.results`, :mod:`.batch` — the self-describing results file and ``python -m dmsmd_ros.batch --mapping``.

The numerical pieces shared with localization live in :mod:`dmsmd_ros.core`
(:mod:`~dmsmd_ros.core.diagonal`, :mod:`~dmsmd_ros.core.gvi`,
:mod:`~dmsmd_ros.core.likelihoods.bernoulli_sigmoid`).  Nothing here imports ROS.
"""
