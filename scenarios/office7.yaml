# The paper's distributed-mapping example (Sec. VII, "Distributed Mapping: An Example"):
# 7 robots on a synthetic office floor, 1000 RBF features (a 40 x 25 grid, 0.8 m apart) plus a bias,
# each robot holding the kernels within 1.75 m of its trajectory (1452 weights in all; the paper: 1458).
# Run:  python -m dmsmd_ros.batch --mapping scenarios/office7.yaml
#       python -m dmsmd_ros.bench mapping
dmsmd_mapping: 1
name: office7
floor: {kind: office, width: 32, height: 20, seed: 1, office_depth: 4.0, corridor_width: 2.0,
        door_width: 1.0, room_width: [3.0, 4.5], core_room_width: [3.5, 6.0]}
robots: {count: 7, seed: 5, overlap: 2.0, room_margin: 0.7}
lidar: {beams: 180, fov_deg: 360, range_min: 0.1, range_max: 8.0, range_noise: 0.02,
        free_per_beam: 1, free_margin: 0.3, no_return: free}
features: {grid: [40, 25], gamma1: 1.0, gamma2: 3.0, threshold: 1.75, cutoff: 1.0e-6}
data: {seed: 0, scan_spacing: 0.22, verification_fraction: 0.036, max_training_points: 100000,
       order: shuffled, gap_radius: 2.5, observed_radius: 0.3, edge_min_mass: 0.05}
estimation:
  steps: 100000
  batch_size: 10
  xi: sqrt_pi_8            # or authors (0.61), or a number
  likelihood_scale: holders  # or robots (c = n, the authors' code), or one
  weights: metropolis      # or sinkhorn (on the shared counts)
  prior: {information: 0.1}
  step_size: {kind: constant, a: 1.0}
  unknown_mass: 0.5
  eval_every: 2000
