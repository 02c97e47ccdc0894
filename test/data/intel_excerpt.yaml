# The first 120 scans of the Intel Research Lab log (intel_excerpt.log, README.md here) made into
# 7 robots with the settings of scenarios/intel7.yaml (overlap 5 scans: the stretches are 17 scans).
dmsmd_mapping: 1
name: intel_excerpt
source: {format: carmen, path: intel_excerpt.log, max_pose_jump: 2.0}
robots: {count: 7, overlap_scans: 5}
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
