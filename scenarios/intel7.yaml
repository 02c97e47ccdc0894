# The Intel Research Lab (Seattle) from its real LiDAR scans (docs/real_data.md): the corrected
# Carmen log of the Radish repository, one robot's 910 scans made into 7 robots — contiguous
# stretches of 130 scans, consecutive ones sharing 20 scans at each end — each streaming its
# scans in time order, one pass; every 10th scan of the log held out as its robot's verification
# set. Features on a 0.5 m grid over the area the scans cover; each robot holds the kernels
# within 1 m of its own LiDAR points.
# The log is not part of the package: source.path is resolved against --data-dir (or
# $DMSMD_DATA_DIR), else against this directory.
# Run:  python -m dmsmd_ros.batch --mapping scenarios/intel7.yaml --data-dir DIR
#       python -m dmsmd_ros.bench realdata --data-dir DIR
dmsmd_mapping: 1
name: intel7
source: {format: carmen, path: intel_lab/intel-corrected.log.gz, max_pose_jump: 2.0}
robots: {count: 7, overlap_scans: 20}
lidar: {range_min: 0.1, free_per_beam: 1, free_margin: 0.3, no_return: free, no_return_range: 4.0}
features: {spacing: 0.5, gamma1: 1.0, gamma2: 7.68, threshold: 1.0, cutoff: 1.0e-6, hold: observed}
data: {holdout_every: 10, observed_radius: 0.3, edge_min_mass: 0.5}
estimation:
  passes: 1                # one pass over the longest training stream (steps = ceil(N / batch_size))
  batch_size: 10
  xi: sqrt_pi_8
  likelihood_scale: holders
  weights: metropolis
  prior: {information: 0.1}
  step_size: {kind: constant, a: 1.0}
  unknown_mass: 0.5
  eval_every: 500
