# A case nobody tuned for: 5 robots along a straight 44 m corridor with offices on both sides,
# 552 RBF features (a 46 x 12 grid, 1 m apart); each robot holds the kernels within 1.75 m of its
# own LiDAR points (features.hold: observed).
# Run:  python -m dmsmd_ros.batch --mapping scenarios/corridor5.yaml
dmsmd_mapping: 1
name: corridor5
floor: {kind: corridor, width: 46, height: 12, corridor: [[1, 6], [45, 6]], seed: 4,
        office_depth: 4.0, corridor_width: 2.0, door_width: 1.0, room_width: [3.0, 4.5]}
robots: {count: 5, overlap: 2.0, room_margin: 0.7}
lidar: {beams: 180, fov_deg: 360, range_min: 0.1, range_max: 8.0, range_noise: 0.02,
        free_per_beam: 1, free_margin: 0.3, no_return: free}
features: {grid: [46, 12], gamma1: 1.0, gamma2: 3.0, threshold: 1.75, cutoff: 1.0e-6, hold: observed}
data: {seed: 0, scan_spacing: 0.22, verification_fraction: 0.036, max_training_points: 100000,
       order: shuffled, gap_radius: 0, observed_radius: 0.3, edge_min_mass: 0.5}
estimation: {steps: 100000, batch_size: 10, xi: sqrt_pi_8, likelihood_scale: holders, weights: metropolis,
             prior: {information: 0.1}, step_size: {kind: constant, a: 1.0}, unknown_mass: 0.5, eval_every: 2000}
