# A small office floor for the full-covariance check of the diagonal approximation:
# 4 robots, 208 RBF features (a 16 x 13 grid, about 1 m apart) plus a bias.
# Run:  python -m dmsmd_ros.batch --mapping scenarios/office_small.yaml --algorithm full_covariance
dmsmd_mapping: 1
name: office_small
floor: {kind: office, width: 16, height: 14, seed: 2, office_depth: 3.0, corridor_width: 1.5,
        door_width: 0.9, room_width: [3.0, 4.5], core_room_width: [3.5, 6.0]}
robots: {count: 4, seed: 0, overlap: 1.5, room_margin: 0.6}
lidar: {beams: 120, fov_deg: 360, range_min: 0.1, range_max: 8.0, range_noise: 0.02,
        free_per_beam: 1, free_margin: 0.3, no_return: free}
features: {grid: [16, 13], gamma1: 1.0, gamma2: 2.0, threshold: 1.3, cutoff: 1.0e-6}
data: {seed: 0, scan_spacing: 0.3, verification_fraction: 0.05, max_training_points: 40000,
       order: shuffled, gap_radius: 2.0, observed_radius: 0.3, edge_min_mass: 0.05}
estimation:
  steps: 4000
  batch_size: 10
  xi: sqrt_pi_8
  likelihood_scale: holders
  weights: metropolis
  prior: {information: 0.1}
  step_size: {kind: constant, a: 1.0}
  unknown_mass: 0.5
  eval_every: 500
